"""The clearance ladder: insertion rate, penetration, jitter and speed of ``FMBPegInsert-v1`` per peg and clearance.

Each trial is one seeded episode of the env itself (PhysX CPU, the env's sim settings unless ``--settings`` says
otherwise) driven by the scripted ``MotionTracker``: the peg is carried from the pre-insertion pose down the path and
pressed to the hole bottom, then held for ``--hold`` control steps. Two cases per cell: ``aligned`` (no in-hand
error) and ``misaligned`` (in-hand error of up to 1 mm / 1 deg, drawn per seed). Recorded per trial:

- ``success``: the env's success at the end (tip >= 10 mm inside the hole, within 5 mm of its axis);
- ``full``: the tip within 1 mm of the inserted depth (25 mm);
- ``penetration``: the deepest point of one body inside the other over the episode (mm), from the exact pieces:
  peg vertices and edge samples tested against the board's convex pieces and vice versa, in true poses
  (:mod:`~mani_assembly.bench.penetration`);
- ``jitter``: RMS of the second difference of the tip position over the hold (um per control step, pose
  differences, since PhysX's body velocity is biased under joints);
- control steps/s of ``env.step`` alone (tracker included, measurement excluded).

Run ``mani-assembly ladder --help`` (or ``python -m mani_assembly.bench.ladder --help``).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

import mani_assembly.envs  # noqa: F401  (registers the tasks, as `import mani_skill.envs` does)
from mani_assembly.bench.penetration import PenetrationProbe
from mani_assembly.cad.fmb import PEG_NAMES
from mani_assembly.cad.fmb_assets import load_fmb_asset
from mani_assembly.control.motion_tracking import MotionTracker, MotionTrackerConfig
from mani_assembly.evaluation.stats import wilson_interval
from mani_assembly.frames import pose_matrix
from mani_assembly.sim import settings as sim_defaults

CASES = {"aligned": (0.0, 0.0), "misaligned": (0.001, 1.0)}  # in-hand error: metres, degrees (upper bounds)
BASE_CONTROL_FREQ = 25  # the tracker's speed and the step budgets are given at this rate and scaled to others
SETTLE_STEP = 2e-6  # m per control step: the peg counts as settled below this
STUCK_STEPS = 12  # control steps (at 25 Hz) ...
STUCK_PROGRESS = 1e-4  # m: ... over which a jammed peg advances less than this along the hole axis


@dataclass(frozen=True)
class Settings:
    sim_freq: int = sim_defaults.SIM_FREQ
    control_freq: int = sim_defaults.CONTROL_FREQ
    contact_offset_mm: float = sim_defaults.CONTACT_OFFSET * 1e3
    position_iterations: int = sim_defaults.SOLVER_POSITION_ITERATIONS
    velocity_iterations: int = sim_defaults.SOLVER_VELOCITY_ITERATIONS

    @classmethod
    def parse(cls, text: str) -> Settings:
        """``sim_freq:control_freq:contact_offset_mm:position_iterations:velocity_iterations``, e.g. 250:25:2:10:1."""
        f = text.split(":")
        if len(f) != 5:
            raise argparse.ArgumentTypeError(f"settings {text!r}: expected sim:control:offset_mm:pos_iters:vel_iters")
        return cls(int(f[0]), int(f[1]), float(f[2]), int(f[3]), int(f[4]))

    @property
    def name(self) -> str:
        return (
            f"{self.sim_freq}:{self.control_freq}:{self.contact_offset_mm:g}:"
            f"{self.position_iterations}:{self.velocity_iterations}"
        )

    def env_kwargs(self) -> dict:
        return dict(
            sim_freq=self.sim_freq,
            control_freq=self.control_freq,
            sim_config=dict(
                scene_config=dict(
                    contact_offset=self.contact_offset_mm * 1e-3,
                    solver_position_iterations=self.position_iterations,
                    solver_velocity_iterations=self.velocity_iterations,
                )
            ),
        )


def run_cell(
    peg: str,
    clearance_mm: float,
    case: str,
    trials: int,
    settings: Settings,
    robot: str,
    hold: int,
    seed0: int,
    pre_insertion: tuple[float, float],
    progress: tqdm | None = None,
) -> dict:
    """Run ``trials`` seeded episodes of one ladder cell and summarize them."""
    noise_pos, noise_rot = CASES[case]
    scale = settings.control_freq / BASE_CONTROL_FREQ
    max_steps = int(round(100 * scale))
    hold_steps = int(round(hold * scale))
    env = gym.make(
        "FMBPegInsert-v1",
        peg=peg,
        robot_uids=robot,
        clearance=clearance_mm * 1e-3,
        pose_noise_pos=noise_pos,
        pose_noise_rot_deg=noise_rot,
        pre_insertion_range=pre_insertion,
        max_episode_steps=max_steps + hold_steps + 1,
        **settings.env_kwargs(),
    )
    asset = load_fmb_asset(peg, clearance_mm * 1e-3)
    trial = _Trial(env.unwrapped, asset, scale, max_steps, hold_steps)
    rows = []
    for k in range(trials):
        rows.append(trial.run(env, seed0 + k))
        if progress is not None:
            progress.update(1)
    env.close()
    return _cell_summary(rows, peg, clearance_mm, case, robot, settings, trial)


class _Trial:
    """One ladder episode: the motion tracker drives the peg in, while the tip is read every control step for the
    penetration into the board's pieces, the jitter once settled at the path's end, and a jam (no progress along the
    axis); ``step_time`` and ``step_count`` add up the env steps of every episode run."""

    def __init__(self, u, asset, scale: float, max_steps: int, hold_steps: int):
        self.u, self.asset, self.max_steps, self.hold_steps = u, asset, max_steps, hold_steps
        self.stuck_steps = int(round(STUCK_STEPS * scale))
        self.probe = PenetrationProbe(asset.peg_pieces, asset.board_pieces)
        base = MotionTrackerConfig()
        self.tracker = MotionTracker(
            MotionTrackerConfig(speed=base.speed / scale, max_lead=base.max_lead, overshoot=base.overshoot)
        )
        self.step_time, self.step_count = 0.0, 0

    def run(self, env, seed: int) -> dict:
        u, tracker, hold_steps = self.u, self.tracker, self.hold_steps
        env.reset(seed=seed)
        tracker.reset()
        board_inv = np.linalg.inv(pose_matrix(u.board_pose[0]))
        # the in-hand error seen from the hole: lateral tip offset and tilt of the true peg vs the believed one
        believed = board_inv @ pose_matrix(u.believed_object_pose().raw_pose[0])
        true = board_inv @ pose_matrix(u.peg.pose.raw_pose[0])
        offset = float(np.linalg.norm((true[:3, 3] - believed[:3, 3])[:2]))
        tilt = float(np.degrees(np.arccos(np.clip(true[:3, 2] @ believed[:3, 2], -1.0, 1.0))))
        tips, pen, success_step, since_end, hold_tips = [], 0.0, None, 0, []
        length = torch.linalg.norm(u.path_poses[0, -1, :3] - u.path_poses[0, 0, :3])
        for k in range(self.max_steps + 3 * hold_steps):
            action = tracker(u)
            t0 = time.perf_counter()
            env.step(action)
            self.step_time += time.perf_counter() - t0
            self.step_count += 1
            info = u.evaluate()
            if success_step is None and bool(info["success"][0]):
                success_step = k + 1
            peg_in_board = board_inv @ pose_matrix(u.peg.pose.raw_pose[0])
            tips.append(peg_in_board[:3, 3].copy())
            if float(info["depth"][0]) > -0.002:  # near or inside the hole: where penetration can happen
                pen = max(pen, self.probe(peg_in_board))
            at_end = bool(tracker._target_s[0] >= length + tracker.config.overshoot - 1e-9)
            since_end = since_end + 1 if at_end else 0
            # the jitter window opens once the peg has settled at the path's end (the tool's PD lag decays)
            settled = len(tips) > 1 and np.linalg.norm(tips[-1] - tips[-2]) < SETTLE_STEP
            if hold_tips or (at_end and (settled or since_end > 2 * hold_steps)):
                hold_tips.append(tips[-1])
            stuck = len(tips) > self.stuck_steps and tips[-self.stuck_steps - 1][2] - tips[-1][2] < STUCK_PROGRESS
            if len(hold_tips) >= hold_steps or (not at_end and (stuck or k + 1 >= self.max_steps)):
                break  # done, or jammed (no progress along the axis over the last stuck_steps: a rim catch)
        tip = np.array(hold_tips if len(hold_tips) >= 3 else tips[-hold_steps:])
        jitter = float(np.sqrt((np.diff(tip, n=2, axis=0) ** 2).sum(axis=1).mean())) if len(tip) >= 3 else float("nan")
        depth = float(info["depth"][0])
        return dict(
            seed=seed,
            offset_mm=offset * 1e3,
            tilt_deg=tilt,
            success=bool(info["success"][0]),
            full=bool(depth >= self.asset.goal_depth - 0.001),
            depth_mm=depth * 1e3,
            lateral_mm=float(info["lateral"][0]) * 1e3,
            penetration_mm=pen * 1e3,
            jitter_um=jitter * 1e6,
            steps_to_success=success_step,
        )


def _cell_summary(
    rows: list[dict], peg: str, clearance_mm: float, case: str, robot: str, settings: Settings, trial: _Trial
) -> dict:
    """A ladder cell's rates (with the Wilson interval), penetration, jitter and speed, over its episodes ``rows``."""
    n_ok = sum(r["success"] for r in rows)
    lo, hi = wilson_interval(n_ok, len(rows))
    ok_rows = [r for r in rows if r["success"]]
    fits = [r for r in rows if r["offset_mm"] <= clearance_mm]
    return dict(
        peg=peg,
        clearance_mm=clearance_mm,
        case=case,
        robot=robot,
        settings=settings.name,
        trials=len(rows),
        successes=n_ok,
        rate=n_ok / len(rows),
        wilson95=[lo, hi],
        within_clearance=dict(trials=len(fits), successes=sum(r["success"] for r in fits)),
        full_rate=sum(r["full"] for r in rows) / len(rows),
        max_penetration_mm=max(r["penetration_mm"] for r in rows),
        median_penetration_mm=statistics.median(r["penetration_mm"] for r in rows),
        median_jitter_um=statistics.median(r["jitter_um"] for r in rows),
        max_jitter_um=max(r["jitter_um"] for r in rows),
        median_steps_to_success=statistics.median(r["steps_to_success"] for r in ok_rows) if ok_rows else None,
        control_steps_per_s=trial.step_count / trial.step_time,
        physics_steps_per_s=trial.step_count * settings.sim_freq / settings.control_freq / trial.step_time,
        failures=[r for r in rows if not r["success"]],
        rows=rows,
    )


def time_settings(
    settings: list[Settings], pegs: list[str], robot: str, rounds: int, pre: tuple[float, float], steps: int = 40
) -> list[dict]:
    """Control steps/s of each settings on the same aligned episodes, interleaved over ``rounds``; best round kept.

    On a shared machine the best round is the least disturbed one, so it is the fairest comparison.
    """
    envs = {}
    for st in settings:
        for peg in pegs:
            envs[st.name, peg] = gym.make(
                "FMBPegInsert-v1",
                peg=peg,
                robot_uids=robot,
                pose_noise_pos=0.0,
                pose_noise_rot_deg=0.0,
                pre_insertion_range=pre,
                max_episode_steps=10 * steps,
                **st.env_kwargs(),
            )
    best: dict[str, float] = {}
    for _ in range(rounds):
        for st in settings:
            total, n = 0.0, 0
            for peg in pegs:
                env = envs[st.name, peg]
                u = env.unwrapped
                tracker = MotionTracker()
                env.reset(seed=0)
                tracker.reset()
                k = int(round(steps * st.control_freq / BASE_CONTROL_FREQ))
                for _ in range(k):
                    action = tracker(u)
                    t0 = time.perf_counter()
                    env.step(action)
                    total += time.perf_counter() - t0
                n += k
            best[st.name] = max(best.get(st.name, 0.0), n / total)
    for env in envs.values():
        env.close()
    return [
        dict(
            settings=st.name,
            control_steps_per_s=best[st.name],
            physics_steps_per_s=best[st.name] * st.sim_freq / st.control_freq,
            sim_seconds_per_s=best[st.name] / st.control_freq,
        )
        for st in settings
    ]


def markdown_table(cells: list[dict]) -> str:
    """One line per (settings, robot, peg, clearance): aligned and misaligned rates, penetration, jitter, speed."""
    by_key: dict[tuple, dict] = {}
    for c in cells:
        by_key.setdefault((c["settings"], c["robot"], c["peg"], c["clearance_mm"]), {})[c["case"]] = c
    lines = [
        "| settings | robot | peg | clearance (mm) | aligned | misaligned 1 mm / 1° | full depth | "
        "max penetration (mm) | median jitter (µm) | control steps/s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (settings, robot, peg, clearance), cases in by_key.items():
        vals = list(cases.values())

        def rate(case: str, cases: dict = cases) -> str:
            c = cases.get(case)
            return f"{c['successes']}/{c['trials']}" if c else "-"

        full = sum(v["full_rate"] * v["trials"] for v in vals) / sum(v["trials"] for v in vals)
        lines.append(
            f"| {settings} | {robot} | {peg} | {clearance:g} | {rate('aligned')} | {rate('misaligned')} | "
            f"{full:.0%} | {max(v['max_penetration_mm'] for v in vals):.3f} | "
            f"{statistics.median(v['median_jitter_um'] for v in vals):.2f} | "
            f"{statistics.mean(v['control_steps_per_s'] for v in vals):.0f} |"
        )
    return "\n".join(lines)


def _floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x]


def _names(text: str) -> list[str]:
    names = list(PEG_NAMES) if text == "all" else [x for x in text.split(",") if x]
    bad = [n for n in names if n not in PEG_NAMES]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown peg(s) {bad}; valid: {', '.join(PEG_NAMES)} or 'all'")
    return names


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="mani-assembly ladder",
        description="Clearance ladder of FMBPegInsert-v1: insertion rate, penetration, jitter and control steps/s "
        "per peg, clearance and alignment case, under the scripted motion tracker (docs/physics.md).",
    )
    p.add_argument("--trials", type=int, default=20, help="seeded episodes per cell (default 20)")
    p.add_argument("--pegs", type=_names, default=list(PEG_NAMES), help="comma-separated peg names or 'all'")
    p.add_argument("--clearances", type=_floats, default=[3.0, 2.0, 1.0, 0.5], help="per-side clearances in mm")
    p.add_argument(
        "--cases",
        default="aligned,misaligned",
        help="comma-separated: aligned (no in-hand error), misaligned (up to 1 mm / 1 deg)",
    )
    p.add_argument("--robot", default="floating_panda_gripper", choices=["floating_panda_gripper", "panda", "xarm7"])
    p.add_argument(
        "--settings",
        type=Settings.parse,
        nargs="+",
        default=[Settings()],
        help="sim settings to compare, each sim_freq:control_freq:contact_offset_mm:pos_iters:vel_iters "
        f"(default: the package's, {Settings().name})",
    )
    p.add_argument(
        "--hold", type=int, default=12, help="control steps held once settled at the path's end (the jitter window)"
    )
    p.add_argument(
        "--pre",
        type=_floats,
        default=[0.015, 0.025],
        help="pre-insertion distance range (m, tip above the opening): short, the free-space approach is not measured",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the first trial; trial i uses seed + i")
    p.add_argument("--out", type=Path, default=Path("runs/ladder.json"), help="JSON results file")
    p.add_argument(
        "--timing",
        type=int,
        default=0,
        metavar="ROUNDS",
        help="only time each --settings on aligned episodes of --pegs (best of ROUNDS interleaved rounds)",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    cases = [c for c in args.cases.split(",") if c]
    for c in cases:
        if c not in CASES:
            raise SystemExit(f"unknown case {c!r}; valid: {', '.join(CASES)}")
    if args.timing:
        rows = time_settings(args.settings, args.pegs, args.robot, args.timing, tuple(args.pre))
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(dict(machine=platform.platform(), robot=args.robot, timing=rows), indent=1))
        print("| settings | control steps/s | physics steps/s | sim s per wall s |\n|---|---|---|---|")
        for r in rows:
            print(
                f"| {r['settings']} | {r['control_steps_per_s']:.0f} | {r['physics_steps_per_s']:.0f} | "
                f"{r['sim_seconds_per_s']:.2f} |"
            )
        return 0
    grid = [(s, peg, c, case) for s in args.settings for peg in args.pegs for c in args.clearances for case in cases]
    cells = []
    t0 = time.time()
    with tqdm(total=len(grid) * args.trials, desc="ladder", unit="trial") as bar:
        for settings, peg, clearance, case in grid:
            bar.set_postfix_str(f"{settings.name} {peg} {clearance:g}mm {case}")
            cells.append(
                run_cell(
                    peg, clearance, case, args.trials, settings, args.robot, args.hold, args.seed, tuple(args.pre), bar
                )
            )
    result = dict(
        command="mani-assembly ladder " + " ".join(sys.argv[1:] if argv is None else argv),
        robot=args.robot,
        trials=args.trials,
        cases={k: dict(pose_noise_pos=v[0], pose_noise_rot_deg=v[1]) for k, v in CASES.items() if k in cases},
        wall_s=time.time() - t0,
        machine=platform.platform(),
        cells=cells,
        table=markdown_table(cells),
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1, default=float))
    print(result["table"])
    print(f"wrote {args.out} ({result['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
