"""Table 1's shipped policies (``baselines/checkpoints/common_start/``): nine runs from one training start and one
budget, as their configs record, and the table's ordering on seeded episodes of the default protocol."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mani_assembly.evaluation.runner import evaluate_task
from mani_assembly.policies import load_policy

FOLDER = Path(__file__).resolve().parents[1] / "baselines" / "checkpoints" / "common_start"
RUNS = [(variant, seed) for variant in ("global", "equiv", "equiv_guided") for seed in (1, 2, 3)]
PROTOCOL = ("floating_panda_gripper", 1.0, None, True, "paper", "in_hand")  # robot .. noise mode


@pytest.mark.parametrize(("variant", "seed"), RUNS, ids=[f"{v}_seed{s}" for v, s in RUNS])
def test_every_run_records_the_same_start_budget_and_protocol(variant: str, seed: int) -> None:
    path = FOLDER / f"{variant}_seed{seed}.pt"
    _, config = load_policy(path)
    assert json.loads(json.dumps(config)) == json.loads(path.with_suffix(".json").read_text())
    assert (config["variant"], config["seed"], config["global_step"]) == (variant, seed, 204_800)
    assert list(config["pre_insertion_mm"]) == [1.0, 100.0] and config["pre_insertion_sampling"] == "log_uniform"
    assert (config["max_episode_steps"], config["init_log_std"], config["total_timesteps"]) == (100, -2.0, 512_000)
    assert (config["reward_mode"], config["preset"], config["noise_mode"]) == ("sparse", "paper", "in_hand")
    # the env's 0-90 deg board tilt (runs that resumed before the option existed record none, and had the default)
    assert list(config.get("board_tilt_deg", [0.0, 90.0])) == [0.0, 90.0]
    assert config["robot"] == "floating_panda_gripper"


def test_the_median_seeds_keep_the_tables_order_on_seeded_episodes() -> None:
    """Seeds 0-2 of the three-prong (the hardest peg for Equiv) under the default protocol: Equiv+Guided and Equiv
    insert each, Global none."""
    outcomes = {
        variant: evaluate_task("three_prong", f"ppo:{FOLDER / f'{variant}_seed{seed}.pt'}", 3, *PROTOCOL, 0)["outcomes"]
        for variant, seed in (("equiv_guided", 2), ("equiv", 1), ("global", 2))
    }
    assert outcomes == {"equiv_guided": [1, 1, 1], "equiv": [1, 1, 1], "global": [0, 0, 0]}
