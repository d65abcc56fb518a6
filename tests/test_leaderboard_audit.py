"""What ``build.py --audit`` rests on: evaluation is deterministic per (policy, task, seed, protocol), also after other
episodes ran in the same process and the same env; and the audit of every committed submission and record passes."""

from __future__ import annotations

import gymnasium as gym
import pytest
import torch
from test_leaderboard import board

from leaderboard import audit
from mani_assembly.evaluation.runner import evaluate_task
from mani_assembly.protocol import env_pose_noise

HORIZON = 100  # steps: the env's limit, the protocol's horizon


def final_part_poses(policy: str, seeds: list[int], noise_mode: str) -> dict[int, torch.Tensor]:
    """The held part's pose after ``HORIZON`` steps of a scripted ``policy`` for each seed, all in one env, in order."""
    import mani_assembly.envs  # noqa: F401  (registers the tasks)
    from mani_assembly.control.motion_tracking import MotionTracker
    from mani_assembly.control.scripted import BlindPush

    env = gym.make(
        "FMBPegInsert-v1",
        peg="rectangle",
        robot_uids="floating_panda_gripper",
        preset="paper",
        noise_mode=noise_mode,
        **env_pose_noise(1.0),
        reset_mode="nominal",
        reconfiguration_freq=0,
        obs_mode="none",
    )
    controller, poses = {"motion_tracking": MotionTracker, "blind_push": BlindPush}[policy](), {}
    for seed in seeds:
        env.reset(seed=seed)
        controller.reset(seed)
        for _ in range(HORIZON):
            env.step(controller(env.unwrapped))
        poses[seed] = env.unwrapped.held_part.pose.raw_pose.clone()
    env.close()
    return poses


# PhysX's solver state survives a reset (the same contact points get other impulses after earlier episodes;
# leaderboard/README.md, "Known limit"). With the rigid tracker that flipped rectangle seed 3 under the observation
# reading (17 mm after seeds 0..2); the tracker's contact mode no longer jams there, and these episodes end to the bit.
@pytest.mark.parametrize(
    ("policy", "noise_mode"),
    [
        ("motion_tracking", "in_hand"),
        ("motion_tracking", "hidden"),
        ("motion_tracking", "observation"),
        ("blind_push", "in_hand"),  # pushes into the board: contacts at every episode
    ],
)
def test_an_episode_ends_in_the_same_pose_alone_or_after_other_episodes(policy, noise_mode):
    after_others = final_part_poses(policy, [0, 1, 2, 3], noise_mode)[3]
    alone = final_part_poses(policy, [3], noise_mode)[3]
    assert torch.equal(after_others, alone), (after_others - alone).abs().max()


def test_an_episodes_outcome_is_the_same_alone_or_after_other_episodes():
    protocol = ("floating_panda_gripper", 1.0, None, False, "paper", "in_hand")  # robot .. noise mode
    in_sequence = evaluate_task("round", "motion_tracking", 3, *protocol, 3)  # seeds 3, 4, 5
    alone = evaluate_task("round", "motion_tracking", 1, *protocol, 5)
    assert in_sequence["outcomes"][2] == alone["outcomes"][0]
    recorded = {"robot": "floating_panda_gripper", "horizon": 100, "preset": "paper", "noise_mode": "in_hand"}
    assert audit.run_episode("motion_tracking", recorded, "round", 5) == alone["outcomes"][0]


def test_the_audit_of_every_committed_submission_and_record_passes(capsys):
    """One episode of every re-runnable committed claim and of every committed record, re-run (``--audit 1``; the
    choice fixed here so that a failure reproduces with ``--audit-seed 0``, drawn at random by the command)."""
    subs, verified = board.HERE / "submissions", board.HERE / "verified"
    status = board.build(subs, verified, None, None, audit_episodes=1, audit_seed=0)
    captured = capsys.readouterr()
    assert status == 0, captured.err + captured.out
