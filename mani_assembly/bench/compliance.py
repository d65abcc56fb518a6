"""The motion tracker and the blind push over a grid of admittance gains x lead-in chamfer x error size.

    python -m mani_assembly.bench.compliance                      # the grid of docs/physics.md
    python -m mani_assembly.bench.compliance --gains 500:10:tcp 500:1:tip --chamfers 2 --errors 1 --episodes 4

A gain cell is ``K_t:K_r:centre``: translational stiffness (N/m), rotational stiffness (N m/rad), and the compliance
centre (``tcp``: the tool centre point; ``tip``: the held part's leading point, a remote centre of compliance).
The virtual masses stay the package's (5 kg, 0.1 kg m^2); the damping is critical for each stiffness
(``D = 2 sqrt(K M)``). Each cell: the floating Panda gripper (``--robot panda`` or ``xarm7``: an arm), the physical
error (``noise_mode="in_hand"``) scaled by ``--errors`` (1 = the paper's 4 mm / 4 deg), every peg on a 0.5 mm-per-side
board with the given chamfer, seeds ``seed_start..seed_start+episodes-1`` (by default 500,000 on: tuning seeds,
disjoint from the tables' 0-99 and the leaderboard's salted seeds; ``--seed-stride 100`` gives each peg its own, so 8
pegs meet 8 different errors), first success within 100 control steps (the protocol's ``success_once``). The tracker
runs once per ``--rotation-gains`` value (its contact mode's ``comply_rotation_gain``). Prints one JSON line per cell
and controller; ``--out`` also writes them all to a JSON file.

    python -m mani_assembly.bench.compliance --gains 500:10:tcp --rotation-gains 1 3 10 --seed-stride 100 \
        --episodes 10 --controllers motion_tracking           # the contact mode's gain (docs/physics.md)
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import gymnasium as gym
import torch

import mani_assembly.envs  # noqa: F401  (registers the tasks)
from mani_assembly.cad.fmb import PEG_NAMES
from mani_assembly.control.admittance import AdmittanceConfig
from mani_assembly.control.motion_tracking import MotionTrackerConfig
from mani_assembly.envs.insertion.env import DEFAULT_ADMITTANCE
from mani_assembly.evaluation.controllers import Controller
from mani_assembly.protocol import env_pose_noise

CONTROLLERS = ("motion_tracking", "blind_push")
TUNING_SEED_START = 500_000


def gains_config(cell: str, base: AdmittanceConfig = DEFAULT_ADMITTANCE) -> AdmittanceConfig:
    """The admittance of a ``K_t:K_r:centre`` cell: ``base`` with those stiffnesses, critical damping, the centre."""
    k_t, k_r, centre = cell.split(":")
    if centre not in ("tcp", "tip"):
        raise ValueError(f"compliance centre {centre!r} is not one of: tcp, tip (in gain cell {cell!r})")
    k_t, k_r = float(k_t), float(k_r)
    return AdmittanceConfig(
        mass_translation=base.mass_translation,
        stiffness_translation=k_t,
        damping_translation=2.0 * math.sqrt(k_t * base.mass_translation),
        mass_rotation=base.mass_rotation,
        stiffness_rotation=k_r,
        damping_rotation=2.0 * math.sqrt(k_r * base.mass_rotation),
        max_offset_translation=base.max_offset_translation,
        max_offset_rotation=base.max_offset_rotation,
        remote_centre=centre == "tip",
    )


def episode_outcomes(
    controller: str,
    pegs,
    seeds,
    horizon: int = 100,
    seed_stride: int = 0,
    rotation_gain: float | None = None,
    robot: str = "floating_panda_gripper",
    **env_kwargs,
) -> list[dict]:
    """One record per episode of ``controller`` over ``pegs`` x ``seeds`` (the i-th peg's seeds shifted by
    ``i * seed_stride``: one seed draws the same error on every peg): success (first within ``horizon``), and
    the error it started with (``start_lateral_mm``, ``start_angle_deg``), and for a failure where the part ended
    (depth and lateral offset in mm, angle to the goal in degrees)."""
    outcomes = []
    for i, peg in enumerate(pegs):
        env = gym.make(
            "FMBPegInsert-v1",
            peg=peg,
            robot_uids=robot,
            noise_mode="in_hand",
            reconfiguration_freq=0,
            obs_mode="none",
            **env_kwargs,
        )
        gain = None if rotation_gain is None else MotionTrackerConfig(comply_rotation_gain=rotation_gain)
        policy = Controller(controller, tracker_config=gain)  # the evaluator's: the tracker with that gain
        for seed in (s + i * seed_stride for s in seeds):
            _, start = env.reset(seed=seed)
            policy.reset(seed)
            steps = 0
            while steps < horizon:
                *_, info = env.step(policy(env.unwrapped, None))
                steps += 1
                if bool(info["success"][0]):
                    break
            record = dict(
                peg=peg,
                seed=seed,
                success=bool(info["success"][0]),
                steps=steps,
                # the in-hand error as it reaches the joint: the true leading point's offset from the path's line
                # and the true turn from the planned orientation, at reset (the believed part is on the path)
                start_lateral_mm=round(float(start["lateral"][0]) * 1e3, 2),
                start_angle_deg=round(math.degrees(float(start["angle"][0])), 2),
            )
            if not record["success"]:
                record.update(
                    depth_mm=round(float(info["depth"][0]) * 1e3, 2),
                    lateral_mm=round(float(info["lateral"][0]) * 1e3, 2),
                    angle_deg=round(math.degrees(float(info["angle"][0])), 2),
                )
            outcomes.append(record)
        env.close()
    return outcomes


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--gains", nargs="+", default=["500:10:tcp", "500:10:tip", "500:3:tip", "500:1:tip", "500:1:tcp", "1000:1:tip"]
    )
    parser.add_argument("--chamfers", type=float, nargs="+", default=[2.0], help="mm, 45 deg (0: a sharp hole)")
    parser.add_argument("--errors", type=float, nargs="+", default=[1.0], help="fraction of 4 mm / 4 deg")
    parser.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=list(CONTROLLERS))
    parser.add_argument(
        "--rotation-gains",
        type=float,
        nargs="+",
        default=[MotionTrackerConfig().comply_rotation_gain],
        help="the tracker's comply_rotation_gain, one cell each (default: the tracker's own)",
    )
    parser.add_argument(
        "--seed-stride", type=int, default=0, help="shift the i-th peg's seeds by i x this (100: 8 pegs, 8 errors)"
    )
    parser.add_argument("--pegs", nargs="+", default=list(PEG_NAMES))
    parser.add_argument(
        "--robot", default="floating_panda_gripper", help="floating_panda_gripper (default), panda or xarm7"
    )
    parser.add_argument("--episodes", type=int, default=4, help="seeds per peg")
    parser.add_argument("--seed-start", type=int, default=TUNING_SEED_START)
    parser.add_argument("--out", type=Path, default=None)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    torch.set_num_threads(1)
    seeds = range(args.seed_start, args.seed_start + args.episodes)
    rows = []
    for gains in args.gains:
        admittance = gains_config(gains)
        for chamfer in args.chamfers:
            for error in args.errors:
                cells = [
                    (c, g)
                    for c in args.controllers
                    for g in (args.rotation_gains if c == "motion_tracking" else [None])
                ]
                for controller, rotation_gain in cells:
                    start = time.process_time()
                    outcomes = episode_outcomes(
                        controller,
                        args.pegs,
                        seeds,
                        seed_stride=args.seed_stride,
                        rotation_gain=rotation_gain,
                        robot=args.robot,
                        admittance=admittance,
                        clearance=0.0005,
                        chamfer=chamfer * 1e-3,
                        **env_pose_noise(error),
                    )
                    row = dict(robot=args.robot, gains=gains, chamfer_mm=chamfer, error=error, controller=controller)
                    if rotation_gain is not None:
                        row["rotation_gain"] = rotation_gain
                    wins = sum(o["success"] for o in outcomes)
                    row.update(successes=wins, episodes=len(outcomes), cpu_s=round(time.process_time() - start, 1))
                    print(json.dumps(row), flush=True)
                    rows.append({**row, "outcomes": outcomes})
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        seed_range = {"seeds": [seeds.start, seeds.stop], "seed_stride": args.seed_stride}
        args.out.write_text(json.dumps({**seed_range, "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
