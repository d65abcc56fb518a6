"""baselines/table2.py: a row per results document, named by variant and joint preset, the paper's numbers beside
the variant whatever the training seed, floors named as floors, both means labelled, and the header reading the
protocol each document records."""

from __future__ import annotations

import sys
from pathlib import Path

from _results import POSE_NOISE, protocol_block, task_result

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "baselines"))
import table2  # noqa: E402


def _doc(policy: str, wins: dict[str, int], preset: str | None, episodes: int = 20, noise_mode="in_hand") -> dict:
    tasks = {task: task_result(w, episodes) for task, w in wins.items()}
    doc = {"suite": "beams", "policy": policy, "robot": "floating_panda_gripper", "pose_noise": dict(POSE_NOISE)}
    if preset is None:  # schema 1: a sentence for a protocol, the error in the grasp
        return {**doc, "schema_version": 1, "tasks": tasks, "protocol": "episodes end at their first success"}
    protocol = protocol_block("floating_panda_gripper", preset, noise_mode, episodes) | {"until_success": True}
    return {**doc, "schema_version": 2, "tasks": tasks, "protocol": protocol}


def test_rows_name_their_joint_preset_and_seeded_checkpoints_get_the_papers_numbers():
    checkpoint = "ppo:baselines/checkpoints/paper_protocol/budget_512k/equiv_guided_seed1.pt"
    sharp = _doc(checkpoint, {"beams/0": 10, "beams/1": 12}, "plan")
    bevelled = _doc(checkpoint, {"beams/0": 18, "beams/1": 20}, "paper")
    floor = _doc("blind_push", {"beams/0": 4, "beams/1": 0}, "plan")
    text = table2.tables([sharp, bevelled, floor])
    assert text.startswith("Zero-shot, floating_panda_gripper, pose error 4 mm / 4 deg (in-hand reading), 20 ")
    assert "| method | beams | mean over assemblies | mean over steps |" in text
    assert "nominal resets, episodes end at their first success." in text
    rows = [line for line in text.splitlines() if line.startswith("| Equiv + Guided")]
    assert rows[0].startswith("| Equiv + Guided, seed 1, plan joints (20 ep.) | 0.55 [")
    assert rows[1].startswith("| Equiv + Guided, seed 1, paper joints (20 ep.) | 0.95 [")
    assert rows[0].endswith("(0.93) | 0.55 (0.93) | 0.55 |"), rows[0]  # the paper's beams and its mean over it
    assert "| Blind push (floor), plan joints (20 ep.) | 0.10 [0.04, 0.23] | 0.10 | 0.10 |" in text  # no paper row


def test_schema_one_results_keep_the_in_hand_sentence():
    doc = _doc("motion_tracking", {"beams/0": 5}, None, episodes=50)
    text = table2.tables([doc])
    assert text.startswith("Zero-shot, floating_panda_gripper, in-hand error 4 mm / 4 deg, 50 episodes per step")
    assert "| Motion Tracking (50 ep.) | 0.10 [" in text
