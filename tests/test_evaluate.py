"""mani-assembly evaluate: the results document (schema 2: protocol, outcomes, paired interval), the Table-1 row,
policies from checkpoints, verification seeds, and its errors."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

import mani_assembly
from mani_assembly.evaluation import RESULTS_SCHEMA_VERSION, verification_seed_start
from mani_assembly.evaluation.evaluate import evaluate, main
from mani_assembly.evaluation.results import format_row
from mani_assembly.policies import MLPActorCritic


def test_motion_tracking_without_noise_succeeds_and_writes_the_results_schema(tmp_path, capsys):
    out = tmp_path / "mt.json"
    code = main(
        "--policy motion_tracking --robot floating_panda_gripper --noise 0 --episodes 2 "
        f"--workers 1 --tasks hexagon,round --out {out}".split()
    )
    assert code == 0
    doc = json.loads(out.read_text())
    assert doc["schema_version"] == 2 and doc["suite"] == "fmb" and doc["policy"] == "motion_tracking"
    assert list(doc["tasks"]) == ["hexagon", "round"]
    for task in doc["tasks"].values():
        assert task["episodes"] == 2 and task["success_rate"] == 1.0 and task["success_at_end"] == 1.0
        assert task["outcomes"] == [1, 1]
        lo, hi = task["ci95"]
        assert 0.0 < lo < 1.0 and hi == pytest.approx(1.0)
    assert doc["mean_success"] == 1.0 and doc["mean_ci95"] == [1.0, 1.0]
    assert doc["protocol"]["pose_noise"] == {"position_m": 0.0, "rotation_deg": 0.0} and "--noise 0" in doc["command"]
    printed = capsys.readouterr().out
    assert "| motion_tracking (floating_panda_gripper) | 1.00 [" in printed and "paper's motion-tracking" in printed


def test_the_results_record_the_protocol_and_every_episode(monkeypatch):
    import gymnasium

    seeds, make = [], gymnasium.make

    class RecordSeeds(gymnasium.Wrapper):
        def reset(self, **kwargs):
            seeds.append(kwargs.get("seed"))
            return self.env.reset(**kwargs)

    monkeypatch.setattr(gymnasium, "make", lambda *a, **k: RecordSeeds(make(*a, **k)))
    doc = evaluate(episodes=2, robot="floating_panda_gripper", workers=1, max_steps=30, tasks=["hexagon"], seed_start=7)
    assert doc["schema_version"] == RESULTS_SCHEMA_VERSION == 2
    assert doc["protocol"] == {
        "robot": "floating_panda_gripper",
        "preset": "paper",
        "noise_mode": "in_hand",
        "pose_noise": {"position_m": 0.004, "rotation_deg": 4.0},
        "horizon": 30,
        "env_horizon_limit": 100,
        "reset_mode": "nominal",
        "episodes": 2,
        "seed_start": 7,
        "until_success": False,
    }
    assert doc["pose_noise"] == doc["protocol"]["pose_noise"]
    assert doc["package_version"] == mani_assembly.__version__ and doc["checkpoint_sha256"] is None
    task = doc["tasks"]["hexagon"]
    assert len(task["outcomes"]) == 2 and set(task["outcomes"]) <= {0, 1}
    assert task["successes"] == sum(task["outcomes"]) and task["success_rate"] == doc["mean_success"]
    lo, hi = doc["mean_ci95"]
    assert 0.0 <= lo <= doc["mean_success"] <= hi <= 1.0
    assert seeds == [7, 8]  # seed_start .. seed_start + episodes - 1
    json.dumps(doc)  # the whole document is JSON


def test_the_hard_preset_and_in_hand_noise_are_recorded(tmp_path):
    doc = evaluate(
        episodes=1, robot="floating_panda_gripper", workers=1, max_steps=3, tasks=["round"], preset="hard",
        noise_mode="in_hand", until_success=True,
    )  # fmt: skip
    proto = doc["protocol"]
    assert (proto["preset"], proto["noise_mode"], proto["seed_start"], proto["until_success"]) == (
        "hard",
        "in_hand",
        0,
        True,
    )
    assert len(doc["tasks"]["round"]["outcomes"]) == 1 and doc["tasks"]["round"]["success_at_end"] is None


def test_a_checkpointed_policy_is_evaluated_through_its_wrapper(tmp_path):
    torch.manual_seed(0)
    path = tmp_path / "policy.pt"
    model = MLPActorCritic(15, 6)
    config = {"obs_dim": 15, "act_dim": 6, "variant": "equiv", "seed": 3}
    torch.save({"model": model.state_dict(), "config": config}, path)
    doc = evaluate(f"ppo:{path}", episodes=1, robot="floating_panda_gripper", workers=1, max_steps=5, tasks=["oval"])
    assert doc["tasks"]["oval"]["episodes"] == 1 and 0.0 <= doc["mean_success"] <= 1.0
    assert "ppo:" in format_row(doc)
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    assert doc["checkpoint_sha256"] == sha and doc["training_seed"] == 3


def test_verification_seeds_come_from_the_checkpoint_hash():
    sha = hashlib.sha256(b"a checkpoint").hexdigest()
    start = verification_seed_start(sha)
    assert start == int(sha[:12], 16) % 1_000_000_000 + 1_000_000 and start >= 1_000_000
    assert verification_seed_start(sha.upper()) == start != verification_seed_start(hashlib.sha256(b"b").hexdigest())
    assert 1_000_000 <= verification_seed_start("f" * 64) < 1_001_000_000
    with pytest.raises(ValueError, match="is not a SHA-256 hex digest"):
        verification_seed_start("not-a-hash")


@pytest.mark.parametrize(
    "argv, message",
    [
        ("--policy dance", "is not one of: motion_tracking"),
        ("--suite lego", "suite 'lego' is not one of: fmb"),
        ("--tasks hexagon,star", "unknown task(s) star"),
        ("--preset soft", "preset 'soft' is not one of: "),
        ("--noise-mode both", "noise_mode 'both' is not one of: in_hand, hidden, observation"),
        ("--suite beams --preset hard", "preset 'hard' is not one of: plan, paper (suite 'beams')"),
    ],
)
def test_bad_arguments_exit_2_with_a_clear_message(argv, message, capsys):
    assert main(argv.split()) == 2
    assert message in capsys.readouterr().err


POOL_SCRIPT = """
import multiprocessing, os, time
from concurrent.futures import ProcessPoolExecutor
from mani_assembly.distributed import exit_with_parent


def worker_pid(_):
    time.sleep(0.5)
    return os.getpid()


if __name__ == "__main__":
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(2, mp_context=context, initializer=exit_with_parent, initargs=(os.getpid(),)) as pool:
        print(" ".join(str(pid) for pid in set(pool.map(worker_pid, range(2)))), flush=True)
        list(pool.map(time.sleep, [120, 120]))  # a long task, as one task of many episodes is
"""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's")
def test_pool_workers_end_when_the_evaluating_process_is_killed(tmp_path):
    script = tmp_path / "pool.py"
    script.write_text(POOL_SCRIPT)
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        workers = [int(pid) for pid in parent.stdout.readline().split()]
        assert workers and all(_alive(pid) for pid in workers)
        parent.kill()  # SIGKILL: no cleanup of its own runs
        parent.wait(timeout=10)
        deadline = time.monotonic() + 10
        while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(pid) for pid in workers), "pool workers outlived their parent"
    finally:
        parent.kill()
