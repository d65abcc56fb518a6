"""``mani-assembly evaluate``: success rates per task with Wilson 95 % intervals, ManiSkill's protocol.

Suites: ``fmb`` (the 8 pegs of ``FMBPegInsert-v1``), one assembly (``beams``, ``drone``, ...: every step of its plan
as ``AssemblyStep-v1``, tasks named ``<assembly>/<step>``) and ``assemblies`` (every step of the six).

Protocol: one CPU env per task, no partial resets, every episode starting at the pre-insertion pose
(``reset_mode="nominal"``), episodes seeded ``seed_start .. seed_start+episodes-1`` (default 0) and run to the time
limit (terminations ignored), reporting ``success_once`` (success at any step: the rate we rank by, with every
episode's outcome) and ``success_at_end``. The geometry is ``--preset`` (pegs: ``paper``, a lead-in chamfer and a
clearance, the default, or ``hard``, 0.5 mm and no chamfer; assembly steps: ``plan``, their plan's geometry, the
default, or ``paper``, the same 2 mm lead-in at every joint's opening) and the 4 mm / 4 deg pose error is
``--noise-mode`` (``in_hand``, the default: the grasp is off, the observation true; ``hidden``: the grasp is off and
only the believed pose is observed; ``observation``: the grasp is exact and only the observed pose is off, unranked
because a blind push passes it; see :mod:`mani_assembly.protocol`, which owns every protocol fact).
``--policy`` also takes the two floors, ``blind_push`` and ``random``. The same seed gives every
task the same draws, so the suite mean gets a paired bootstrap interval (``mean_ci95``). The JSON written here is the
results format the leaderboard consumes (``schema_version`` 2, the protocol recorded in full with the package
version and the checkpoint's SHA-256). ManiSkill's protocol also reconfigures at every reset: in our tasks
a reconfiguration only re-draws the peg or the step (everything else is drawn at each reset from the seed), and a
task here is one peg or one step, so ``reconfiguration_freq=0`` gives the same draws at a third of the cost. (Not
the same physics to the bit: PhysX keeps solver state across resets, so an episode after others can end 0.005-0.1 mm
from the same episode alone; see leaderboard/README.md, "Known limit".)
For assembly suites the results also give, per assembly, the pooled success over its steps and the product of the
per-step rates (the whole-assembly success that independent steps would give).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import signal
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from datetime import datetime, timezone
from functools import partial
from pathlib import Path

import numpy as np

from mani_assembly import protocol
from mani_assembly.evaluation.controllers import Controller
from mani_assembly.evaluation.stats import paired_bootstrap_mean, wilson_interval
from mani_assembly.hashing import file_sha256
from mani_assembly.protocol import (
    ASSEMBLY_PRESET,
    DEFAULT_NOISE_MODE,
    FMB_PRESET,
    POSE_NOISE,
    RESET_MODE,
    SEAT_TOLERANCE_M,
    SEED_START,
    STEP_SUCCESS,
    STEP_SUCCESS_MODES,
    check_protocol,
    default_robot,
    env_pose_noise,
    suites,
)

__all__ = [
    "RESULTS_SCHEMA_VERSION",
    "evaluate",
    "evaluate_task",
    "format_row",
    "main",
    "suites",
    "task_env",
    "verification_seed_start",
]

RESULTS_SCHEMA_VERSION = 2
PAPER_MOTION_TRACKING = {  # Table 1 of the paper, for the printed comparison
    "rectangle": 0.72,
    "round": 0.62,
    "oval": 0.72,
    "hexagon": 0.54,
    "arch": 0.7,
    "square_circle": 0.56,
    "double_square": 0.72,
    "three_prong": 0.54,
}


def task_env(
    task: str, preset: str | None = None, plan: str | Path | None = None, step_success: str = STEP_SUCCESS
) -> tuple[str, dict]:
    """The env id and keyword arguments of one task: a peg name or ``<assembly>/<step>``, with its ``preset``
    (default :func:`default_preset`). With ``plan`` (a plan folder or plan.json: bring your own CAD) the step of
    ``<name>/<step>`` is that plan's, whatever the name; ``step_success`` is an assembly step's success (``1cm``, the
    protocol's, or ``seat``)."""
    if "/" in task:
        assembly, _, step = task.partition("/")
        where = {"plan": str(plan)} if plan is not None else {"assembly": assembly}
        kwargs = {**where, "step": int(step), "preset": preset or ASSEMBLY_PRESET}
        if step_success != STEP_SUCCESS:
            kwargs["success"] = step_success
        return "AssemblyStep-v1", kwargs
    return "FMBPegInsert-v1", {"peg": task, "preset": preset or FMB_PRESET}


def verification_seed_start(checkpoint_sha256: str) -> int:
    """The first episode seed of a re-evaluation of a checkpoint: derived from its hash, at least 1e6, so far from
    the seeds ``0..99`` a submitter evaluates (and could tune) on, yet the same for everyone who re-runs it."""
    digest = str(checkpoint_sha256).strip().lower()
    if len(digest) < 12 or any(c not in "0123456789abcdef" for c in digest):
        raise ValueError(f"verification_seed_start: {checkpoint_sha256!r} is not a SHA-256 hex digest")
    return int(digest[:12], 16) % 1_000_000_000 + 1_000_000


def exit_with_parent(parent_pid: int) -> None:
    """Pool initializer: end this worker when the evaluating process dies (Linux), even mid-task.

    A pool worker otherwise notices its parent's death only when it next talks to it, which in the middle of a task
    of many episodes is minutes later; a killed ``mani-assembly evaluate`` left its workers running.
    """
    if sys.platform.startswith("linux"):
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    if os.getppid() != parent_pid:  # the parent died before the prctl
        os._exit(1)


def evaluate_task(
    task: str,
    policy: str,
    episodes: int,
    robot: str,
    noise: float,
    max_steps: int | None,
    until_success: bool = False,
    preset: str = FMB_PRESET,
    noise_mode: str = DEFAULT_NOISE_MODE,
    seed_start: int = SEED_START,
    plan: str | Path | None = None,
    progress: bool = True,
    step_success: str = STEP_SUCCESS,
) -> dict:
    """Run ``episodes`` episodes of one task, seeds ``seed_start..``; returns counts, the outcome of every episode,
    where each ended (``ends``: depth, lateral offset and angle against the success thresholds) and the horizon
    (picklable, for worker processes). ``plan``: the plan folder of an ``<name>/<step>`` task (see :func:`task_env`).

    ``until_success`` ends an episode at its first success (``success_once`` is then known; ``success_at_end`` is
    not measured): the same rate we rank by, for a fraction of the CPU when most episodes succeed early.
    """
    import gymnasium as gym
    import torch
    from tqdm import tqdm

    import mani_assembly.envs  # noqa: F401  (registers the tasks, as `import mani_skill.envs` does)

    torch.set_num_threads(1)  # one env per process: tiny tensors, extra threads would only spin against the others
    controller = Controller(policy)
    env_id, task_kwargs = task_env(task, preset, plan, step_success)
    env = controller.wrap(
        gym.make(
            env_id,
            **task_kwargs,
            robot_uids=robot,
            **env_pose_noise(noise),
            noise_mode=noise_mode,
            reset_mode=RESET_MODE,
            reconfiguration_freq=0,  # one peg or step per task: reconfiguring would rebuild the same scene
            obs_mode="none",  # the controllers read the env (motion tracking) or the wrapper's observation
        )
    )
    limit = int(gym.spec(env_id).max_episode_steps)
    horizon = int(max_steps or limit)
    once = at_end = 0
    outcomes: list[int] = []
    ends: list[dict] = []
    start = time.perf_counter()
    seeds = range(seed_start, seed_start + episodes)
    bar = tqdm(seeds, desc=f"{policy.split(':')[0]} {task}", unit="episode", leave=False, disable=not progress)
    for seed in bar:
        obs, _ = env.reset(seed=seed)
        controller.reset(seed)
        hit = False
        for _ in range(horizon):
            obs, _, _, _, info = env.step(controller(env, obs))
            hit = hit or bool(info["success"][0])
            if hit and until_success:
                break
        once += int(hit)
        outcomes.append(int(hit))
        at_end += int(bool(info["success"][0]))
        ends.append(_episode_end(env.unwrapped, info))
    env.close()
    return {
        "task": task,
        "once": once,
        "at_end": at_end,
        "episodes": episodes,
        "outcomes": outcomes,
        "ends": ends,
        "horizon": horizon,
        "env_horizon_limit": limit,
        "wall_s": time.perf_counter() - start,
    }


def _episode_end(base, info: dict) -> dict:
    """Where an episode ended, in mm and deg, beside the success thresholds it was held to."""
    core = base.insertion
    return {
        "depth_mm": 1e3 * float(info["depth"][0]),
        "lateral_mm": 1e3 * float(info["lateral"][0]),
        "angle_deg": float(np.rad2deg(float(info["angle"][0]))),
        "need_depth_mm": 1e3 * float(core.success_depth[0]),
        "max_lateral_mm": 1e3 * float(core.success_lateral[0]),
        "max_angle_deg": float(np.rad2deg(float(core.success_angle[0]))),
    }


def evaluate(
    policy: str = "motion_tracking",
    suite: str = "fmb",
    episodes: int = 100,
    robot: str | None = None,
    noise: float = 1.0,
    workers: int = 2,
    max_steps: int | None = None,
    tasks: list[str] | None = None,
    until_success: bool = False,
    preset: str | None = None,
    noise_mode: str = DEFAULT_NOISE_MODE,
    seed_start: int = SEED_START,
    step_success: str = STEP_SUCCESS,
) -> dict:
    """Evaluate ``policy`` on every task of ``suite`` (or the listed ``tasks`` of it); returns the results document.

    ``robot`` defaults to the Panda for ``fmb`` and to the floating Panda gripper for the assembly suites.
    ``preset`` is the geometry (default :func:`default_preset`: ``paper`` pegs, ``plan`` joints), ``noise_mode``
    where the pose error goes, and the episodes use seeds ``seed_start .. seed_start + episodes - 1``.
    ``step_success`` is an assembly step's success: ``1cm`` (Table 2's protocol) or ``seat`` (the full depth).
    """
    tasks, robot, recorded_preset = _check_arguments(
        policy, suite, episodes, robot, tasks, preset, noise_mode, seed_start, step_success
    )
    start = time.perf_counter()
    args = [
        (t, policy, episodes, robot, noise, max_steps, until_success, recorded_preset, noise_mode, seed_start)
        for t in tasks
    ]
    rows = _run_tasks(args, workers, step_success)
    results = {row["task"]: _task_result(row, until_success) for row in rows}
    mean = sum(r["success_rate"] for r in results.values()) / len(results)
    _, low, high = paired_bootstrap_mean([r["outcomes"] for r in results.values()])
    pose_noise = {key: value * noise for key, value in POSE_NOISE.items()}
    checkpoint = policy.partition(":")[2] or None
    doc = {
        "schema_version": RESULTS_SCHEMA_VERSION,
        "suite": suite,
        "policy": policy,
        "robot": robot,
        "protocol": {
            "robot": robot,
            "preset": recorded_preset,
            "noise_mode": noise_mode,
            "pose_noise": pose_noise,
            "horizon": rows[0]["horizon"],
            "env_horizon_limit": rows[0]["env_horizon_limit"],
            "reset_mode": RESET_MODE,
            "episodes": episodes,
            "seed_start": seed_start,
            "until_success": bool(until_success),
            **({} if suite == "fmb" else {"step_success": step_success}),
        },
        "pose_noise": pose_noise,
        "package_version": _package_version(),
        "checkpoint_sha256": file_sha256(checkpoint) if checkpoint else None,
        "training_seed": _training_seed(checkpoint),
        "mean_success": mean,
        "mean_ci95": [low, high],
        "tasks": results,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "wall_time_s": round(time.perf_counter() - start, 1),
    }
    if suite != "fmb":
        doc["assemblies"] = assembly_summaries(results)
    return doc


def _check_arguments(
    policy: str,
    suite: str,
    episodes: int,
    robot: str | None,
    tasks: list[str] | None,
    preset: str | None,
    noise_mode: str,
    seed_start: int,
    step_success: str,
) -> tuple[list[str], str, str]:
    """:func:`evaluate`'s arguments checked against the protocol, with clear errors. Returns the tasks (all the
    suite's by default), the robot (the suite's default) and the preset the results record."""
    if step_success not in STEP_SUCCESS_MODES:
        raise ValueError(f"step_success {step_success!r} is not one of: {', '.join(STEP_SUCCESS_MODES)}")
    if step_success != STEP_SUCCESS and suite == "fmb":
        raise ValueError(f"step_success {step_success!r} is an assembly step's; the fmb suite has none")
    known = suites()
    protocol.check_suite(suite)
    recorded_preset = check_protocol(suite, preset, noise_mode)
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    if isinstance(seed_start, bool) or not isinstance(seed_start, int) or seed_start < 0:
        raise ValueError(f"seed_start must be a non-negative integer, got {seed_start!r}")
    protocol.check_policy(policy)
    unknown = [t for t in tasks or () if t not in known[suite]]
    if unknown:
        raise ValueError(f"unknown task(s) {', '.join(unknown)} in suite {suite!r}; valid: {', '.join(known[suite])}")
    return list(tasks or known[suite]), robot or default_robot(suite), recorded_preset


def _run_tasks(args: list[tuple], workers: int, step_success: str) -> list[dict]:
    """:func:`evaluate_task` on each argument tuple, in ``workers`` processes (spawned: a fork of a process that
    already runs SAPIEN and torch threads can deadlock), in order."""
    if workers <= 1:
        return [evaluate_task(*a, step_success=step_success) for a in args]
    with ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=exit_with_parent,
        initargs=(os.getpid(),),
    ) as pool:
        return list(pool.map(partial(evaluate_task, step_success=step_success), *zip(*args)))


def _task_result(row: dict, until_success: bool) -> dict:
    """One task's entry of the results document, from its :func:`evaluate_task` row."""
    rate = row["once"] / row["episodes"]
    return {
        "success_rate": rate,
        "episodes": row["episodes"],
        "successes": row["once"],
        "ci95": list(wilson_interval(row["once"], row["episodes"])),
        "success_once": rate,
        "success_at_end": None if until_success else row["at_end"] / row["episodes"],
        "outcomes": row["outcomes"],
        "wall_time_s": round(row["wall_s"], 1),
    }


def _package_version() -> str:
    import mani_assembly

    return str(mani_assembly.__version__)


def _training_seed(checkpoint: str | None) -> int | None:
    """The training seed in a checkpoint's config (``baselines/ppo.py``'s ``seed``), or None."""
    if not checkpoint:
        return None
    from mani_assembly.policies import load_policy

    seed = load_policy(checkpoint)[1].get("seed")
    return int(seed) if seed is not None else None


def assembly_summaries(tasks: dict) -> dict:
    """Per assembly: mean per-step success (Table 2's number), pooled success with its Wilson interval, and the
    product of the per-step rates (whole-assembly success if the steps were independent)."""
    out: dict[str, dict] = {}
    for name in dict.fromkeys(t.partition("/")[0] for t in tasks):
        rows = [r for t, r in tasks.items() if t.partition("/")[0] == name]
        wins, n = sum(r["successes"] for r in rows), sum(r["episodes"] for r in rows)
        product = 1.0
        for r in rows:
            product *= r["success_rate"]
        out[name] = {
            "steps": len(rows),
            "mean_step_success": sum(r["success_rate"] for r in rows) / len(rows),
            "pooled_success": wins / n,
            "ci95": list(wilson_interval(wins, n)),
            "product_of_steps": product,
        }
    return out


def task_cells(results: dict) -> list[str]:
    """Per task, in order: its success rate and Wilson interval as a table cell, ``0.95 [0.89, 0.98]``."""
    return [f"{t['success_rate']:.2f} [{t['ci95'][0]:.2f}, {t['ci95'][1]:.2f}]" for t in results["tasks"].values()]


def format_row(results: dict) -> str:
    """A Table-1-style markdown header and row: per-task success with its interval, and the mean."""
    names = list(results["tasks"])
    cells = task_cells(results)
    header = "| policy | " + " | ".join(names) + " | mean |"
    rule = "|---" * (len(names) + 2) + "|"
    row = f"| {results['policy']} ({results['robot']}) | " + " | ".join(cells) + f" | {results['mean_success']:.2f} |"
    return "\n".join([header, rule, row])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mani-assembly evaluate", description=__doc__)
    parser.add_argument("--policy", default="motion_tracking", help=f"one of: {', '.join(protocol.POLICY_KINDS)}")
    parser.add_argument("--suite", default="fmb", help="fmb, assemblies, or one assembly (beams, drone, ...)")
    parser.add_argument(
        "--episodes", type=int, default=100, help="episodes per task (seeds seed_start..seed_start+N-1)"
    )
    parser.add_argument("--seed-start", type=int, default=SEED_START, help=f"seed of the first episode ({SEED_START})")
    parser.add_argument(
        "--preset",
        default=None,
        help="geometry: for the fmb suite paper (chamfer and clearance, default) or hard (0.5 mm, no chamfer); for "
        "assembly suites plan (the plan's sharp joints, default) or paper (the same 2 mm lead-in at every joint)",
    )
    parser.add_argument(
        "--noise-mode",
        default=DEFAULT_NOISE_MODE,
        help="where the 4 mm / 4 deg pose error goes: in_hand (the grasp itself, default), hidden (the grasp, "
        "and only the believed pose is observed) or observation (only the observed pose; unranked)",
    )
    parser.add_argument(
        "--robot", default=None, help="panda, floating_panda_gripper or xarm7 (default: panda for fmb, else floating)"
    )
    parser.add_argument("--noise", type=float, default=1.0, help="fraction of the 4 mm / 4 deg in-hand error")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (one env each)")
    parser.add_argument("--max-steps", type=int, default=None, help="episode horizon (default: the env's limit)")
    parser.add_argument("--tasks", default=None, help="comma-separated subset of the suite's tasks (default: all)")
    parser.add_argument(
        "--until-success",
        action="store_true",
        help="end each episode at its first success (success_once as usual; success_at_end not measured)",
    )
    parser.add_argument(
        "--step-success",
        default=STEP_SUCCESS,
        help=f"an assembly step's success: 1cm (Table 2's protocol, default) or seat (the full depth, within "
        f"{SEAT_TOLERANCE_M * 1e3:g} mm, as a whole-assembly rollout asks)",
    )
    parser.add_argument("--out", default=None, help="write the results JSON here")
    args = parser.parse_args(argv)
    tasks = [t for t in args.tasks.split(",") if t] if args.tasks else None
    try:
        results = evaluate(
            args.policy,
            args.suite,
            args.episodes,
            args.robot,
            args.noise,
            args.workers,
            args.max_steps,
            tasks,
            args.until_success,
            preset=args.preset,
            noise_mode=args.noise_mode,
            seed_start=args.seed_start,
            step_success=args.step_success,
        )
    except ValueError as error:
        print(f"mani-assembly evaluate: {error}", file=sys.stderr)
        return 2
    results["command"] = "mani-assembly evaluate " + " ".join(argv if argv is not None else sys.argv[1:])
    print(format_row(results))
    lo, hi = results["mean_ci95"]
    print(f"mean {results['mean_success']:.3f}, paired-bootstrap 95 % interval [{lo:.3f}, {hi:.3f}]")
    if args.policy == "motion_tracking" and args.suite == "fmb":
        paper = sum(PAPER_MOTION_TRACKING.values()) / len(PAPER_MOTION_TRACKING)
        print(f"paper's motion-tracking row: mean {paper:.2f} (0.54-0.72)")
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(results, indent=2) + "\n")
        print(f"wrote {out}")
    return 0
