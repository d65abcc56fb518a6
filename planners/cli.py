"""``mani-assembly plan ...``: plan your own assembly, rebuild the six shipped plans, or check a plan.

mani-assembly plan <mesh-folder> --units mm --out <dir> [--poses poses.json] [--clearance 0.5] [--base PART]
    ends with the task check (every step as AssemblyStep-v1, one whole Assembly-v1 rollout; <dir>/task_check.json;
    exit 1 when a step fails); --no-task-check skips it
mani-assembly plan --all [--jobs 2] [--backend ray [--address auto]]   # the six shipped assemblies -> tasks/<assembly>/
mani-assembly plan check <plan-dir|plan.json|assembly> [...]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from mani_assembly.distributed import add_backend_arguments, map_jobs
from mani_assembly.geometry.errors import GeometryError

USAGE_ERRORS = (ValueError, FileNotFoundError, GeometryError, RuntimeError)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="mani-assembly plan", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("folder", nargs="?", help="folder of part meshes (OBJ/STL/PLY), assembled or part-local + --poses")
    p.add_argument("--units", default="m", help="units of the meshes (and poses): mm, cm, m, in (default m)")
    p.add_argument(
        "--poses",
        help="JSON: part -> 4x4 matrix or {xyz, quat [qw, qx, qy, qz]} placing part-local meshes "
        "(default: poses.json in the folder, if there)",
    )
    p.add_argument(
        "--clearance",
        type=float,
        help="per-side gap (mm) the physics collision pieces keep at every mating pair, made where the parts meet; "
        "visual meshes stay as designed (default 0.5 when any part is decomposed here, 0 when a collision.json has "
        "every part)",
    )
    p.add_argument("--repair", action="store_true", help="let trimesh close meshes that are not watertight")
    p.add_argument(
        "--gravity-pass",
        action="store_true",
        help="first search every orientation with upward insertions forbidden; fall back to the full search "
        "(where upward insertions are tried last at each node) if that finds nothing",
    )
    p.add_argument("--cache", help="folder for cached CoACD pieces (default ~/.cache/mani-assembly/coacd)")
    p.add_argument(
        "--coacd-seconds",
        type=float,
        help="CPU seconds CoACD's refinement may spend on one part before it stops with an error (default 60)",
    )
    p.add_argument(
        "--max-pieces",
        type=int,
        help="most exact convex pieces (plane splits of the part's concave edges) a part may have; a part that "
        "needs more (an organic mesh, many curved bores) goes to CoACD (default 512)",
    )
    p.add_argument("--out", help="output folder for plan.json and fixtures/ (default tasks/<name>)")
    p.add_argument("--name", help="assembly name (default: the folder's name, or its parent's for .../parts)")
    p.add_argument("--base", help="part the holding arm holds throughout (optional)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--budget", type=int, default=400, help="(part, direction) evaluations per orientation")
    p.add_argument(
        "--time-limit",
        type=float,
        default=300.0,
        help="safety net: CPU seconds the parts and the sequence search may take before planning stops with an "
        "error (default 300); the search itself stops on --budget, so the plan does not depend on the machine's load",
    )
    p.add_argument("--all", action="store_true", help="rebuild the six shipped plans (in parallel)")
    p.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), help="processes for --all")
    add_backend_arguments(p)
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument(
        "--no-task-check",
        action="store_true",
        help="skip the task check that ends planning one folder: every step as AssemblyStep-v1 (floating gripper, "
        "zero error, the motion tracker, 3 seeds) and one whole Assembly-v1 rollout, written to task_check.json",
    )
    return p


def _plan_one(job: dict) -> dict:
    """One ``plan_assembly`` call (its keyword arguments), for the ``--all`` pool as for one folder: a usage error
    becomes the row's ``error``, so one failed assembly does not stop the others."""
    from planners.pipeline import plan_assembly

    try:
        return plan_assembly(**job)
    except USAGE_ERRORS as exc:
        return {"assembly": job["name"], "error": str(exc)}


def _print_summary(rows: list[dict]) -> None:
    print(
        f"{'assembly':<14} {'parts':>5} {'evals':>6} {'stab':>5} {'dual':>5} {'rrt':>4} {'search s':>9} "
        f"{'total s':>8} {'CPU s':>7} {'x ref':>6}  sequence"
    )
    for r in rows:
        if "error" in r:
            print(f"{r['assembly']:<14} FAILED: {r['error']}")
            continue
        s = r["seconds"]
        print(
            f"{r['assembly']:<14} {r['parts']:>5} {r['evaluations']:>6} {r['stability_sims']:>5} "
            f"{r['dual_arm_checks']:>5} {r['rrt_calls']:>4} {s['search']:>9.1f} {s['total']:>8.1f} "
            f"{r['cpu_seconds']['total']:>7.1f} {r.get('reference_ratio', float('nan')):>6.0f}  "
            f"{' > '.join(r['sequence'])}"
        )
        if r.get("steps"):
            engaged = ", ".join(
                f"{s['part']} {s['engaged_mm']:.2f}" + ("" if s["kind"] == "insertion" else " (a placement)")
                for s in r["steps"]
            )
            print(f"{'':<14} engaged along the insertion path (mm): {engaged}")
        for g in r.get("collision_gate", []):
            how = (
                f"{g['pieces']} exact pieces ({g['cpu_seconds']:.1f} CPU s; {g.get('note', '')})"
                if g.get("method") == "exact"
                else f"{g['pieces']} CoACD pieces (threshold {g['threshold']}, {g['tries']} tries, "
                f"{g['cpu_seconds']:.1f} CPU s{', cached' if g['cached'] else ''}"
                + (f"; {g['note']}" if g.get("note") else "")
                + ")"
            )
            print(
                f"{'':<14} collision {g['part']}: {how}, min gap {g['min_gap_m'] * 1e3:.3f} mm, "
                f"volume {100 * g['volume_error']:.2f} % off"
            )


def _check(argv: list[str]) -> int:
    from planners.check import PlanCheckError, check_plan

    p = argparse.ArgumentParser(prog="mani-assembly plan check", description="re-verify plans from their files")
    p.add_argument("plans", nargs="+", help="plan folders, plan.json files or shipped assembly names")
    p.add_argument("--no-stability", action="store_true")
    p.add_argument("--no-fixtures", action="store_true")
    args = p.parse_args(argv)
    failed = 0
    for target in args.plans:
        t0 = time.time()
        try:
            report = check_plan(target, stability=not args.no_stability, fixtures=not args.no_fixtures)
        except (PlanCheckError, FileNotFoundError, ValueError) as exc:
            print(f"FAIL {target}: {exc}")
            failed += 1
            continue
        counts = ", ".join(f"{v} {k}" for k, v in report.checks.items())
        print(f"ok   {target} ({time.time() - t0:.1f} s): {counts}")
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    """Entry point for ``mani-assembly plan``; ``argv`` is everything after ``plan``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "check":
        return _check(argv[1:])
    args = _parser().parse_args(argv)
    if args.all:
        return _plan_all(args)
    if not args.folder:
        _parser().print_usage()
        print("error: give a mesh folder, --all, or check <plan>")
        return 2
    return _plan_folder(args)


def _plan_all(args: argparse.Namespace) -> int:
    """``--all``: the six shipped assemblies, one fresh process each; 1 if any failed."""
    from mani_assembly.cad.assemblies import ASSEMBLY_NAMES
    from mani_assembly.paths import assets_dir, tasks_dir

    common = dict(units="m", base=None, seed=args.seed, budget=args.budget, time_limit=args.time_limit)
    jobs = [
        dict(folder=assets_dir() / n / "parts", out=tasks_dir() / n, name=n, progress=False, **common)
        for n in ASSEMBLY_NAMES
    ]
    t0 = time.time()
    # one job per assembly, each in a fresh process: OMPL's global RNG is seeded once per process, so plans are
    # reproducible only when no plan runs after another in the same process
    rows = map_jobs(
        _plan_one,
        jobs,
        backend=args.backend,
        address=args.address,
        workers=max(1, args.jobs),
        desc="plan --all",
        quiet=args.quiet,
        fresh_process=True,
    )
    _print_summary(rows)
    where = f"{args.jobs} process(es)" if args.backend == "local" else f"Ray ({args.address or 'this machine'})"
    print(f"wall time {time.time() - t0:.1f} s on {where}")
    return 1 if any("error" in r for r in rows) else 0


def _plan_folder(args: argparse.Namespace) -> int:
    """One mesh folder: plan it, then (unless ``--no-task-check``) run the task check; 2 if planning failed, 1 if a
    step fails the check."""
    from mani_assembly.paths import tasks_dir

    folder = Path(args.folder)
    name = args.name or (folder.resolve().parent.name if folder.name == "parts" else folder.resolve().name)
    out = Path(args.out) if args.out else tasks_dir() / name
    row = _plan_one(
        dict(
            folder=folder,
            out=out,
            units=args.units,
            name=name,
            base=args.base,
            seed=args.seed,
            budget=args.budget,
            time_limit=args.time_limit,
            progress=not args.quiet,
            poses=args.poses,
            repair=args.repair,
            clearance=None if args.clearance is None else args.clearance * 1e-3,
            cache_dir=Path(args.cache) if args.cache else None,
            coacd_seconds=args.coacd_seconds,
            gravity_pass=args.gravity_pass,
            max_pieces=args.max_pieces,
        )
    )
    _print_summary([row])
    if "error" in row:
        return 2
    print(f"wrote {out / 'plan.json'}")
    print(json.dumps({k: row[k] for k in ("evaluations", "seconds")}))
    if args.no_task_check:
        return 0
    # the check runs the simulator's tasks (torch, ManiSkill): it lives with the evaluator, imported only here
    from mani_assembly.evaluation.task_check import report_task_check

    return report_task_check(out, progress=not args.quiet)


if __name__ == "__main__":
    sys.exit(main())
