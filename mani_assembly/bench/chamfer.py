"""The motion tracker over a grid of board clearance x lead-in chamfer, aligned and misaligned (docs/physics.md).

    python -m mani_assembly.bench.chamfer                       # the table of docs/physics.md (32 episodes a cell)
    python -m mani_assembly.bench.chamfer --split               # the paper board, translation or rotation error only
    python -m mani_assembly.bench.chamfer --clearances 0.5 --chamfers 2 --pegs hexagon --episodes 4

Each cell: the default motion tracker on the floating Panda gripper with the default admittance, the 4 mm / 4 deg
error read as an observation error (``noise_mode="observation"``; "aligned": no error), seeds ``0..episodes-1`` of
each peg, up to 100 control steps. Prints one JSON line per cell.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import torch

import mani_assembly.envs  # noqa: F401  (registers the tasks)
from mani_assembly.control.motion_tracking import track_until_success
from mani_assembly.protocol import POSE_NOISE, env_pose_noise

GRID_PEGS = ("round", "hexagon", "arch", "double_square")


def tracker_successes(pegs, episodes: int, **env_kwargs) -> tuple[int, int]:
    """(successes, episodes) of the motion tracker over ``pegs`` x seeds ``0..episodes-1``."""
    wins = n = 0
    for peg in pegs:
        env = gym.make(
            "FMBPegInsert-v1",
            peg=peg,
            robot_uids="floating_panda_gripper",
            noise_mode="observation",
            reconfiguration_freq=0,
            obs_mode="none",
            **env_kwargs,
        )
        for seed in range(episodes):
            env.reset(seed=seed)
            wins += int(bool(track_until_success(env, 100)["success"][0]))
            n += 1
        env.close()
    return wins, n


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--clearances", type=float, nargs="+", default=[0.5, 1.0], help="mm per side")
    parser.add_argument("--chamfers", type=float, nargs="+", default=[0.0, 1.0, 2.0, 3.0], help="mm, 45 deg")
    parser.add_argument("--pegs", nargs="+", default=list(GRID_PEGS))
    parser.add_argument("--episodes", type=int, default=8, help="seeds per peg")
    parser.add_argument("--split", action="store_true", help="paper preset, translation-only and rotation-only error")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.split:
        pos, rot = POSE_NOISE["position_m"], POSE_NOISE["rotation_deg"]  # each error alone
        cells = [dict(preset="paper", pose_noise_pos=p, pose_noise_rot_deg=r) for p, r in ((pos, 0.0), (0.0, rot))]
    else:
        cells = [
            dict(clearance=c * 1e-3, chamfer=ch * 1e-3, **env_pose_noise(e))
            for c in args.clearances
            for ch in args.chamfers
            for e in (0.0, 1.0)
        ]
    for cell in cells:
        start = time.perf_counter()
        wins, n = tracker_successes(args.pegs, args.episodes, **cell)
        print(json.dumps({**cell, "successes": wins, "episodes": n, "wall_s": round(time.perf_counter() - start, 1)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
