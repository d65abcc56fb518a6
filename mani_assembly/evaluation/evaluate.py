"""``mani-assembly evaluate``: success rates per task with Wilson 95 % intervals, ManiSkill's protocol.

Suites: ``fmb`` (the 8 pegs of ``FMBPegInsert-v1``), one assembly (``beams``, ``drone``, ...: every step of its plan
as ``AssemblyStep-v1``, tasks named ``<assembly>/<step>``) and ``assemblies`` (every step of the six).

Protocol (:mod:`mani_assembly.protocol` owns every fact of it; :mod:`mani_assembly.evaluation.runner` runs it): one
CPU env per task, every episode starting at the pre-insertion pose, episodes seeded ``seed_start ..
seed_start+episodes-1`` (default 0) and run to the time limit, reporting ``success_once`` (the rate we rank by, with
every episode's outcome) and ``success_at_end``. The geometry is ``--preset`` (pegs: ``paper``, a lead-in chamfer and
a clearance, the default, or ``hard``, 0.5 mm and no chamfer; assembly steps: ``plan``, their plan's geometry, the
default, or ``paper``, the same 2 mm lead-in at every joint's opening) and the 4 mm / 4 deg pose error is
``--noise-mode`` (``in_hand``, the default: the grasp is off, the observation true; ``hidden``: the grasp is off and
only the believed pose is observed; ``observation``: the grasp is exact and only the observed pose is off, unranked
because a blind push passes it). ``--policy`` also takes the two floors, ``blind_push`` and ``random``. The JSON
written here is the results format the leaderboard consumes (:mod:`mani_assembly.evaluation.results`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from mani_assembly import protocol
from mani_assembly.distributed import add_backend_arguments
from mani_assembly.evaluation.results import format_row, results_document
from mani_assembly.evaluation.runner import run_tasks
from mani_assembly.protocol import (
    DEFAULT_NOISE_MODE,
    SEAT_TOLERANCE_M,
    SEED_START,
    STEP_SUCCESS,
    STEP_SUCCESS_MODES,
    check_protocol,
    default_robot,
    suites,
)

__all__ = ["evaluate", "main"]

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
    backend: str = "local",
    address: str | None = None,
    resume: str | Path | None = None,
) -> dict:
    """Evaluate ``policy`` on every task of ``suite`` (or the listed ``tasks`` of it); returns the results document.

    ``robot`` defaults to the Panda for ``fmb`` and to the floating Panda gripper for the assembly suites.
    ``preset`` is the geometry (default: ``paper`` pegs, ``plan`` joints), ``noise_mode`` where the pose error goes,
    and the episodes use seeds ``seed_start .. seed_start + episodes - 1``. ``step_success`` is an assembly step's
    success: ``1cm`` (Table 2's protocol) or ``seat`` (the full depth). One job per task (its whole seed range), run
    by ``backend`` (``local`` worker processes or ``ray`` tasks, on the cluster at ``address``): the document is the
    same either way but for its timing fields. ``resume``: a folder keeping each task's row as it finishes, so that
    the same evaluation stopped and started again runs only the tasks not written yet.
    """
    tasks, robot, recorded_preset = _check_arguments(
        policy, suite, episodes, robot, tasks, preset, noise_mode, seed_start, step_success
    )
    start = time.perf_counter()
    args = [
        (t, policy, episodes, robot, noise, max_steps, until_success, recorded_preset, noise_mode, seed_start)
        for t in tasks
    ]
    rows = run_tasks(args, workers, step_success, backend=backend, address=address, resume=resume)
    run = {"suite": suite, "policy": policy, "robot": robot, "noise": noise}
    held_to = {
        "preset": recorded_preset,
        "noise_mode": noise_mode,
        "episodes": episodes,
        "seed_start": seed_start,
        "until_success": until_success,
        **({} if suite == "fmb" else {"step_success": step_success}),
    }
    return results_document(rows, run, held_to, time.perf_counter() - start)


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


def _add_protocol_arguments(parser: argparse.ArgumentParser) -> None:
    """What is evaluated: the policy, the suite, its episodes and seeds, the geometry, the robot and the error."""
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


def _add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """How it runs: the workers and their backend, resuming, the horizon, the tasks, the success and the output."""
    parser.add_argument("--workers", type=int, default=2, help="worker processes (one env each)")
    add_backend_arguments(parser)
    parser.add_argument(
        "--resume",
        default=None,
        metavar="DIR",
        help="keep each task's result in DIR as it finishes; run again with the same DIR to skip the tasks done",
    )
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


def _report(results: dict, args: argparse.Namespace) -> None:
    """Print the results' row and mean (beside the paper's for the tracker on the pegs); write them to ``--out``."""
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mani-assembly evaluate", description=__doc__)
    _add_protocol_arguments(parser)
    _add_run_arguments(parser)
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
            backend=args.backend,
            address=args.address,
            resume=args.resume,
        )
    except ValueError as error:
        print(f"mani-assembly evaluate: {error}", file=sys.stderr)
        return 2
    results["command"] = "mani-assembly evaluate " + " ".join(argv if argv is not None else sys.argv[1:])
    _report(results, args)
    return 0
