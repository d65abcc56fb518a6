"""The PPO seed sweep (3 variants x 3 seeds of ``ppo.py``, Table 1's runs) as resumable jobs of one engine.

    python baselines/sweep.py --runs-dir runs/sweep -- --total-timesteps 512000 --stop-at-timesteps 204800
    python baselines/sweep.py --runs-dir /shared/sweep --backend ray --address auto -- ...   # on a Ray cluster

Every (variant, seed) is one job (``mani_assembly.distributed.map_jobs``: local worker processes or Ray tasks) that
runs ``ppo.py --variant V --seed K --run-name V_seedK --runs-dir DIR`` plus the options after ``--``. A run that
holds its whole budget is not trained again; a run stopped mid-way (the sweep killed, a node lost) continues from its
last checkpoint (``--resume``), so the sweep started again finishes what is left. Each finished run's record is
written atomically to ``DIR/<run>/sweep_result.json`` and all of them, in sweep order, to ``DIR/sweep.json``. On a
cluster, DIR must be storage every node sees, and every node needs this repository at the same path
(docs/scaling.md).
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
for path in (HERE, ROOT):  # run as a script: ppo.py beside it, the repository's packages above
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))


from mani_assembly.distributed import add_backend_arguments, exit_with_parent, map_jobs, write_json_atomic  # noqa: E402

VARIANTS = ("global", "equiv", "equiv_guided")
SEEDS = (1, 2, 3)
SET_BY_THE_SWEEP = ("--variant", "--seed", "--run-name", "--runs-dir", "--resume")


def ppo_options(ppo_args: list[str]):
    """``ppo.py``'s ``Args`` from its command-line options, checked (imported here: ppo.py imports torch, which the
    sweep's worker processes need not load before they start a run)."""
    import tyro
    from ppo import Args

    return tyro.cli(Args, args=ppo_args)


def budget(args) -> int:
    """The env steps a run with these ``ppo.py`` options holds when it is finished: whole updates up to
    ``--total-timesteps``, stopped at the first update past ``--stop-at-timesteps`` if that comes first."""
    batch = args.num_envs * args.num_steps
    end = (args.total_timesteps // batch) * batch
    if args.stop_at_timesteps is not None:
        end = min(end, math.ceil(args.stop_at_timesteps / batch) * batch)
    return end


def held_steps(checkpoint: Path) -> int:
    """The env steps a run's last checkpoint holds (0 without one)."""
    if not checkpoint.is_file():
        return 0
    import torch

    return int(torch.load(checkpoint, map_location="cpu", weights_only=True)["global_step"])


def run_one(job: dict) -> dict:
    """One ``ppo.py`` run to its budget: started, continued from its checkpoint, or left as it is when finished.
    Its output goes to ``<run>/sweep.log``; an exit other than 0 raises, naming that log."""
    run_dir = Path(job["runs_dir"]) / job["run_name"]
    checkpoint = run_dir / "checkpoints" / "last.pt"
    start = time.perf_counter()
    if held_steps(checkpoint) < job["budget"]:
        cmd = [sys.executable, str(HERE / "ppo.py"), "--variant", job["variant"], "--seed", str(job["seed"])]
        cmd += ["--run-name", job["run_name"], "--runs-dir", job["runs_dir"], *job["ppo_args"]]
        cmd += ["--resume"] if checkpoint.is_file() else []
        run_dir.mkdir(parents=True, exist_ok=True)
        log = run_dir / "sweep.log"
        with log.open("a") as out:
            code = subprocess.run(
                cmd, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, preexec_fn=partial(exit_with_parent, os.getpid())
            ).returncode
        if code != 0:
            raise RuntimeError(f"{job['run_name']}: ppo.py exited with {code}; its output is in {log}")
    return {
        "variant": job["variant"],
        "seed": job["seed"],
        "run_name": job["run_name"],
        "checkpoint": str(checkpoint.relative_to(job["runs_dir"])),
        "global_step": held_steps(checkpoint),
        "wall_s": round(time.perf_counter() - start, 1),
    }


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ours, ppo_args = (argv[: argv.index("--")], argv[argv.index("--") + 1 :]) if "--" in argv else (argv, [])
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    parser.add_argument("--seeds", nargs="+", type=int, default=list(SEEDS))
    parser.add_argument("--runs-dir", type=Path, default=Path("runs/sweep"), help="the runs' folders and sweep.json")
    parser.add_argument("--workers", type=int, default=1, help="runs at once (each runs --num-envs env processes)")
    add_backend_arguments(parser)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(ours)
    taken = [a for a in ppo_args if a.split("=")[0] in SET_BY_THE_SWEEP]
    if taken:
        parser.error(f"{', '.join(taken)}: the sweep sets {', '.join(SET_BY_THE_SWEEP)} of each run itself")
    runs_dir = args.runs_dir.resolve()
    options = ppo_options(ppo_args)  # checked once, before any job starts
    steps = budget(options)
    jobs = [
        {
            "variant": v,
            "seed": s,
            "run_name": f"{v}_seed{s}",
            "runs_dir": str(runs_dir),
            "ppo_args": ppo_args,
            "budget": steps,
        }
        for v in args.variants
        for s in args.seeds
    ]
    rows = map_jobs(
        run_one,
        jobs,
        backend=args.backend,
        address=args.address,
        workers=max(1, args.workers),
        result_paths=[runs_dir / j["run_name"] / "sweep_result.json" for j in jobs],
        desc="ppo sweep",
        quiet=args.quiet,
        fresh_process=True,  # one run per process: a run's torch and env state never leak into the next
        cpus_per_job=options.num_envs,
    )
    write_json_atomic(runs_dir / "sweep.json", {"ppo_args": ppo_args, "budget": steps, "runs": rows})
    for r in rows:
        print(f"{r['run_name']:<20} {r['global_step']:>9} env steps  {runs_dir / r['checkpoint']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
