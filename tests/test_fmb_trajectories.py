"""The peg task keeps its behaviour: fixed-seed episodes with the floating gripper follow recorded trajectories.

The reference (``tests/data/fmb_trajectories.json``) was recorded before the insertion core was split out of
``FMBPegInsert-v1``; regenerate it only on purpose, with ``python tests/test_fmb_trajectories.py --record``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import mani_assembly.envs  # noqa: F401
from mani_assembly.control.motion_tracking import MotionTracker

REFERENCE = Path(__file__).resolve().parent / "data" / "fmb_trajectories.json"
CASES = [("hexagon", 0, "tracker"), ("three_prong", 3, "tracker"), ("round", 5, "random"), ("arch", 7, "random")]
STEPS = 30


def rollout(peg: str, seed: int, policy: str) -> np.ndarray:
    """Held-part poses ``(STEPS + 1, 7)`` of one seeded episode (reset, then ``STEPS`` control steps)."""
    env = gym.make("FMBPegInsert-v1", peg=peg, robot_uids="floating_panda_gripper", preset="hard")  # as recorded
    base = env.unwrapped
    env.reset(seed=seed)
    tracker, generator = MotionTracker(), torch.Generator().manual_seed(seed)
    poses = [base.peg.pose.raw_pose[0].clone()]
    for _ in range(STEPS):
        if policy == "tracker":
            action = tracker(base)
        else:
            action = torch.rand((1, 6), generator=generator) * 2 - 1
        env.step(action)
        poses.append(base.peg.pose.raw_pose[0].clone())
    env.close()
    return torch.stack(poses).double().numpy()


def test_fixed_seed_episodes_follow_the_recorded_trajectories():
    reference = json.loads(REFERENCE.read_text())
    for peg, seed, policy in CASES:
        expected = np.asarray(reference[f"{peg}/{seed}/{policy}"])
        actual = rollout(peg, seed, policy)
        error = np.abs(actual - expected).max()
        assert error < 1e-5, f"{peg} seed {seed} ({policy}): trajectory differs by {error:.2e}"


if __name__ == "__main__" and "--record" in sys.argv:
    REFERENCE.parent.mkdir(exist_ok=True)
    data = {f"{p}/{s}/{k}": np.round(rollout(p, s, k), 7).tolist() for p, s, k in CASES}
    REFERENCE.write_text(json.dumps(data) + "\n")
    print(f"recorded {len(data)} trajectories to {REFERENCE}")
