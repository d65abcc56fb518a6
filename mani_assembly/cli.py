"""The ``mani-assembly`` command: build assets, run the demo, benchmark, measure physics, plan assemblies."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from mani_assembly.protocol import ASSEMBLY_PRESET, DEFAULT_NOISE_MODE, NOISE_MODES, POLICY_KINDS


def _cmd_assets_build(args: argparse.Namespace) -> int:
    from mani_assembly.cad.fmb_assets import build_fmb_assets

    sets = [args.set] if args.set != "all" else ["fmb", *_assembly_names()]
    for name in sets:
        start = time.perf_counter()
        if name == "fmb":
            reports = build_fmb_assets()
            worst = min(r["min_gap_mm"] / r["clearance_mm"] for r in reports)
            print(
                f"fmb: {len(reports)} peg/board assets verified and written to assets/fmb "
                f"(worst gap {worst:.3f} x clearance) in {time.perf_counter() - start:.1f} s"
            )
        else:
            from mani_assembly.cad.assemblies import build_assembly_assets
            from mani_assembly.paths import assets_dir

            summary = build_assembly_assets(name, assets_dir())
            print(f"{name}: {json.dumps(summary, default=str)} ({time.perf_counter() - start:.1f} s)")
    return 0


def _assembly_names() -> list[str]:
    try:
        from mani_assembly.cad.assemblies import ASSEMBLY_NAMES
    except ImportError:
        return []
    return list(ASSEMBLY_NAMES)


def _cmd_demo(args: argparse.Namespace) -> int:
    from mani_assembly.demo import run_assembly_demo
    from mani_assembly.evaluation.rollout import failure_text

    summary = run_assembly_demo(
        assembly=args.assembly,
        controller=args.controller,
        seed=args.seed,
        noise=args.noise,
        out_dir=Path(args.out),
        video=not args.no_video,
        frame_every=args.frame_every,
        noise_mode=args.noise_mode,
        preset=args.preset,
    )
    done = sum(1 for s in summary["steps"] if s["success"])
    if summary["whole_success"]:
        outcome = f"SUCCESS: the whole {summary['assembly']} assembly ({done} insertions)"
    else:
        outcome = f"FAILURE at {failure_text(summary['failure'])}; {done} insertions done"
    print(
        f"{outcome} with {summary['controller']} in {summary['sim_time_s']:.1f} s simulated, "
        f"{summary['wall_time_s']:.0f} s wall; video {summary.get('video')}, summary {summary['summary']}"
    )
    return 0


def _cmd_demo_peg(args: argparse.Namespace) -> int:
    from mani_assembly.demo import run_demo

    summary = run_demo(
        peg=args.peg,
        robot=args.robot,
        seed=args.seed,
        noise=args.noise,
        out_dir=Path(args.out),
        video=not args.no_video,
    )
    outcome = "SUCCESS" if summary["success"] else "FAILURE"
    print(
        f"{outcome}: {summary['peg']} peg with {summary['robot']}, depth {1000 * summary['depth']:.1f} mm after "
        f"{summary['steps']} steps; video {summary.get('video')}, summary {summary['summary']}"
    )
    return 0


def _cmd_demo_steps(args: argparse.Namespace) -> int:
    from mani_assembly.demo import run_step_pictures

    summary = run_step_pictures(args.plan, Path(args.out), seed=args.seed, width=args.width, height=args.height)
    for s in summary["steps"]:
        print(
            f"step {s['step']} {s['moving']}: {'inserted' if s['inserted'] else 'NOT inserted'}, {s['depth_mm']:.1f} mm"
        )
    print(f"wrote {summary['picture']}")
    return 0 if all(s["inserted"] for s in summary["steps"]) else 1


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.ppo:
        from mani_assembly.bench.ppo_throughput import format_result, run_ppo_throughput

        result = run_ppo_throughput(env_steps=args.ppo_env_steps)
        print(json.dumps(result, indent=2) if args.json else format_result(result))
        return 0
    if args.planner:
        from mani_assembly.bench.planner import run_planner_benchmark

        result = run_planner_benchmark(_planner_assemblies(args.assemblies), rounds=args.rounds)
        if args.json:
            print(json.dumps(result, indent=2))
        else:
            for name, row in result["assemblies"].items():
                rounds = ", ".join(f"{c:.1f}" for c in row["cpu_seconds_rounds"])
                print(
                    f"{name:>16}: {row['cpu_seconds']['total']:.1f} CPU s (goal {row['cpu_goal']:g}; rounds {rounds}; "
                    f"{row['wall_seconds']:.1f} s wall), {row['ratio']:.0f} x the reference "
                    f"({row['reference_cpu_seconds']:.3f} CPU s)"
                )
        return 0
    if args.imports:
        from mani_assembly.bench.imports import run_import_benchmark

        result = run_import_benchmark(rounds=args.rounds)
        if args.json:
            print(json.dumps(result, indent=2))
        else:
            for name, row in result["commands"].items():
                print(f"{name:>32}: {row['median_s']:.2f} s, {row['ratio']:.2f} x {result['reference']}")
        return 0
    from mani_assembly.bench.speed import run_speed_benchmark

    result = run_speed_benchmark(steps=args.steps, warmup=args.warmup, rounds=args.rounds)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for name, row in result["envs"].items():
            print(f"{name:>40}: {row['steps_per_s']:.1f} control steps/s")
        print(
            f"ratio ours(panda)/theirs = {result['ratio']:.2f}, floating gripper = {result['ratio_floating']:.2f}, "
            f"AssemblyStep-v1 = {result['ratio_assembly_step']:.2f}, Assembly-v1 = {result['ratio_assembly']:.2f}"
        )
    return 0


def _forward(module: str, argv: list[str]) -> int:
    import importlib

    try:
        target = importlib.import_module(module)
    except ModuleNotFoundError as error:
        if error.name != module:
            raise
        print(f"mani-assembly: {module} is not part of this installation", file=sys.stderr)
        return 2
    return int(target.main(argv) or 0)


FORWARDED = {
    "ladder": ("mani_assembly.bench.ladder", "clearance ladder: insertion rate vs clearance (docs/physics.md)"),
    "plan": ("planners.cli", "offline assembly planning (sequence, grasps, IK, motion, fixtures)"),
    "dataset": ("planners.dataset", "a dataset of planned variants of the six families (index, card; docs/dataset.md)"),
    "evaluate": ("mani_assembly.evaluation.evaluate", "success rates per task with Wilson intervals (JSON)"),
    "rollout": ("mani_assembly.evaluation.rollout", "whole-assembly rollouts of Assembly-v1 (JSON, video)"),
    "demos": ("mani_assembly.demonstrations", "demonstrations of a suite's tasks, ManiSkill's format; replay"),
}
"""Subcommands that parse their own arguments: name -> (module with a ``main(argv)``, help)."""


def _add_demo_options(demo: argparse.ArgumentParser) -> None:
    """The options both demos take: seed, in-hand error, output folder, no video."""
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument(
        "--noise", type=float, default=0.0, help="in-hand pose error as a fraction of 4 mm / 4 deg (default 0)"
    )
    demo.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    demo.add_argument("--no-video", action="store_true", help="skip rendering (no Vulkan renderer needed)")


def _add_assets_parser(sub) -> None:
    assets = sub.add_parser("assets", help="asset generation")
    assets_sub = assets.add_subparsers(dest="assets_command", required=True)
    build = assets_sub.add_parser("build", help="build and verify collision assets into assets/")
    build.add_argument("--set", default="fmb", help="fmb, one assembly name, or all (default: fmb)")
    build.set_defaults(func=_cmd_assets_build)


def _add_demo_parsers(sub) -> None:
    """The three demos: ``demo`` (a whole assembly), ``demo-peg`` and ``demo-steps``."""
    demo = sub.add_parser("demo", help="a whole assembly in one two-arm Assembly-v1 rollout; write mp4 + JSON")
    demo.add_argument("--assembly", default="beams", help="a shipped assembly (default: beams)")
    demo.add_argument("--controller", default="motion_tracking", help=f"one of: {', '.join(POLICY_KINDS)}")
    _add_demo_options(demo)
    demo.add_argument("--frame-every", type=int, default=2, help="control steps per rendered frame (default 2)")
    demo.add_argument(
        "--noise-mode",
        choices=NOISE_MODES,
        default=DEFAULT_NOISE_MODE,
        help="where the --noise error goes: the grasp after the lift (in_hand, default; hidden: the same, only the "
        "believed pose observed) or only the held part's seen pose (observation, unranked)",
    )
    demo.add_argument(
        "--preset",
        default=ASSEMBLY_PRESET,
        help="the joints: plan (the plan's sharp holes, default) or paper (a 2 mm lead-in at every joint)",
    )
    demo.set_defaults(func=_cmd_demo)

    demo = sub.add_parser("demo-peg", help="run FMBPegInsert-v1 with the scripted motion tracker; write mp4 + JSON")
    demo.add_argument("--peg", default="hexagon", help="one of the 8 FMB pegs (default: hexagon)")
    demo.add_argument("--robot", default="panda", help="panda, floating_panda_gripper or xarm7 (default: panda)")
    _add_demo_options(demo)
    demo.set_defaults(func=_cmd_demo_peg)

    steps = sub.add_parser(
        "demo-steps", help="every step of a plan as AssemblyStep-v1 with the tracker, drawn as one PNG (start, end)"
    )
    steps.add_argument("plan", help="a plan folder or plan.json")
    steps.add_argument("--out", required=True, help="the PNG to write")
    steps.add_argument("--seed", type=int, default=0)
    steps.add_argument("--width", type=int, default=320, help="pixels per frame (default 320 x 240)")
    steps.add_argument("--height", type=int, default=240)
    steps.set_defaults(func=_cmd_demo_steps)


def _planner_assemblies(spec: str) -> tuple[str, ...]:
    """``--assemblies``: comma-separated shipped assembly names, or ``all``."""
    from mani_assembly.cad.assemblies import ASSEMBLY_NAMES

    names = tuple(ASSEMBLY_NAMES) if spec == "all" else tuple(n.strip() for n in spec.split(",") if n.strip())
    unknown = [n for n in names if n not in ASSEMBLY_NAMES]
    if unknown:
        raise SystemExit(f"--assemblies: unknown {', '.join(unknown)} (the shipped six: {', '.join(ASSEMBLY_NAMES)})")
    return names


def _add_bench_parser(sub) -> None:
    bench = sub.add_parser("bench", help="control steps/s of FMBPegInsert-v1 vs ManiSkill's PegInsertionSide-v1")
    bench.add_argument("--json", action="store_true", help="print the result as JSON")
    bench.add_argument("--steps", type=int, default=300, help="timed control steps per env and round")
    bench.add_argument("--warmup", type=int, default=30, help="untimed steps per env before timing")
    bench.add_argument("--rounds", type=int, default=3, help="interleaved rounds; medians are reported")
    bench.add_argument(
        "--imports", action="store_true", help="start-up cost of the light entry points, as a ratio to import numpy"
    )
    bench.add_argument(
        "--planner", action="store_true", help="planning CPU seconds, as a ratio to a fixed reference workload"
    )
    bench.add_argument(
        "--assemblies",
        default="plumber_block,drone",
        help="--planner: the shipped assemblies to plan, comma-separated, or 'all' (default plumber_block,drone)",
    )
    bench.add_argument(
        "--ppo",
        action="store_true",
        help="PPO training steps/s vs env-only steps/s of its vector env (a short baselines/ppo.py run)",
    )
    bench.add_argument(
        "--ppo-env-steps", type=int, default=256, help="--ppo: env-only vector steps timed (default 256)"
    )
    bench.set_defaults(func=_cmd_bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mani-assembly", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    _add_assets_parser(sub)
    _add_demo_parsers(sub)
    _add_bench_parser(sub)
    for name, (module, text) in FORWARDED.items():
        p = sub.add_parser(name, help=text, add_help=False)
        p.add_argument("rest", nargs=argparse.REMAINDER)
        p.set_defaults(func=lambda a, module=module: _forward(module, a.rest))
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in FORWARDED:  # these parse their own arguments, --help included
        return _forward(FORWARDED[argv[0]][0], argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
