"""mani-assembly evaluate: the results document, the Table-1 row, policies from checkpoints, and its errors."""

from __future__ import annotations

import json

import pytest
import torch

from mani_assembly.evaluation.evaluate import evaluate, format_row, main
from mani_assembly.policies import MLPActorCritic


def test_motion_tracking_without_noise_succeeds_and_writes_the_results_schema(tmp_path, capsys):
    out = tmp_path / "mt.json"
    code = main(
        "--policy motion_tracking --robot floating_panda_gripper --noise 0 --episodes 2 "
        f"--workers 1 --tasks hexagon,round --out {out}".split()
    )
    assert code == 0
    doc = json.loads(out.read_text())
    assert doc["schema_version"] == 1 and doc["suite"] == "fmb" and doc["policy"] == "motion_tracking"
    assert list(doc["tasks"]) == ["hexagon", "round"]
    for task in doc["tasks"].values():
        assert task["episodes"] == 2 and task["success_rate"] == 1.0 and task["success_at_end"] == 1.0
        lo, hi = task["ci95"]
        assert 0.0 < lo < 1.0 and hi == pytest.approx(1.0)
    assert doc["mean_success"] == 1.0
    printed = capsys.readouterr().out
    assert "| motion_tracking (floating_panda_gripper) | 1.00 [" in printed and "paper's motion-tracking" in printed


def test_a_checkpointed_policy_is_evaluated_through_its_wrapper(tmp_path):
    torch.manual_seed(0)
    path = tmp_path / "policy.pt"
    model = MLPActorCritic(15, 6)
    torch.save({"model": model.state_dict(), "config": {"obs_dim": 15, "act_dim": 6, "variant": "equiv"}}, path)
    doc = evaluate(f"ppo:{path}", episodes=1, robot="floating_panda_gripper", workers=1, max_steps=5, tasks=["oval"])
    assert doc["tasks"]["oval"]["episodes"] == 1 and 0.0 <= doc["mean_success"] <= 1.0
    assert "ppo:" in format_row(doc)


@pytest.mark.parametrize(
    "argv, message",
    [
        ("--policy dance", "is not one of: motion_tracking"),
        ("--suite lego", "suite 'lego' is not one of: fmb"),
        ("--tasks hexagon,star", "unknown task(s) star"),
    ],
)
def test_bad_arguments_exit_2_with_a_clear_message(argv, message, capsys):
    assert main(argv.split()) == 2
    assert message in capsys.readouterr().err
