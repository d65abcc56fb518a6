"""baselines/rollouts.py: one row per rollout file with its joint preset, and the step products matched by
controller kind, noise and preset (never a sharp-joint product beside a bevelled-joint rollout)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "baselines"))
import rollouts  # noqa: E402


def _rollout(preset: str | None, whole: int) -> dict:
    protocol = {"noise_fraction": 1.0, "noise_mode": "observation"}
    if preset is not None:  # files written before Assembly-v1 had presets carry none
        protocol["preset"] = preset
    step = {"moving": "post_right", "reached": 5, "success": whole, "rate": whole / 5, "failures": {}}
    summary = {
        "episodes": 5,
        "whole_success": whole,
        "whole_rate": whole / 5,
        "whole_wilson95": [0.0, 1.0],
        "steps": [step],
        "product_of_step_rates": whole / 5,
        "median_sim_time_s": 17.0,
        "median_wall_s": 4.0,
    }
    return {"assembly": "beams", "controller": "motion_tracking", "protocol": protocol, "summary": summary}


def _steps(product: float) -> dict:
    return {
        "robot": "floating_panda_gripper",
        "tasks": {"beams/0": {"episodes": 20}},
        "assemblies": {"beams": {"product_of_steps": product}},
    }


def test_rows_carry_their_joints_and_get_the_product_of_the_same_joints():
    rows, table = rollouts.build(
        [_rollout("paper", 3), _rollout(None, 1)], {"mt1": _steps(0.25), "mt1-paper": _steps(0.5)}
    )
    by_preset = {r["preset"]: r for r in rows}
    assert set(by_preset) == {"plan", "paper"}  # a file without a preset is the plan's joints
    assert by_preset["paper"]["assembly_step_product"] == 0.5
    assert by_preset["plan"]["assembly_step_product"] == 0.25
    assert "| beams | motion_tracking | 1 | observation | paper | 3/5 = 0.60 [0.00, 1.00] | 3/5 | 0.5 (" in table
    rows, _ = rollouts.build([_rollout("paper", 3)], {"mt1": _steps(0.25)})
    assert rows[0]["assembly_step_product"] is None  # no bevelled-joint step results given: no product shown


def test_the_best_controller_is_the_one_with_most_whole_assemblies_then_parts_seated_never_a_floor():
    def row(controller: str, whole: int, seated: int, noise_mode: str = "in_hand") -> dict:
        r = _rollout("plan", whole)
        r["protocol"]["noise_mode"], r["controller"] = noise_mode, controller
        r["summary"]["steps"][0]["success"] = seated
        return r

    docs = [row("motion_tracking", 0, 3), row("hybrid:eg.pt", 0, 4), row("blind_push", 0, 5)]
    assert rollouts.best_controller(rollouts.build(docs, {})[0]) == "hybrid:eg.pt"
    docs.append(row("ppo:eg.pt", 1, 1))
    assert rollouts.best_controller(rollouts.build(docs, {})[0]) == "ppo:eg.pt"
    # rows of another noise reading do not count
    assert rollouts.best_controller(rollouts.build([row("ppo:x.pt", 5, 5, "observation")], {})[0]) is None


def test_a_checkpoint_gets_its_own_step_product_before_its_kinds():
    """Two Equiv+Guided checkpoints (the zero-shot one and the fine-tuned one) are both ``eg``: each takes the step
    results named by its file stem when given (``equiv_guided_seat1``), and the seat's are marked as such."""
    fine, zero = _rollout("plan", 2), _rollout("plan", 0)
    fine["controller"] = "ppo:baselines/checkpoints/assembly_finetune/equiv_guided_seat.pt"
    zero["controller"] = "ppo:baselines/checkpoints/common_start/equiv_guided_seed3.pt"
    seat = _steps(0.75)
    seat["protocol"] = {"step_success": "seat"}
    rows, _ = rollouts.build([fine, zero], {"equiv_guided_seat1": seat, "eg1": _steps(0.25)})
    by = {r["controller"].split("/")[-1]: r for r in rows}
    assert by["equiv_guided_seat.pt"]["assembly_step_product"] == 0.75
    assert by["equiv_guided_seat.pt"]["assembly_step_source"].endswith("20 ep/step, to the seat")
    assert by["equiv_guided_seed3.pt"]["assembly_step_product"] == 0.25
