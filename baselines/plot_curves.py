"""Learning curves of PPO runs from their TensorBoard logs: training success vs environment steps, one line per run.

    python baselines/plot_curves.py runs/ppo_global runs/ppo_equiv runs/ppo_equiv_guided \
        --out baselines/checkpoints/learning_curves.png

The training success is measured on the episodes each run trains on: for ``equiv_guided`` those start along the
path above the curriculum's lower bound (drawn dashed on a second axis), so its curve is not comparable to
evaluation from the pre-insertion pose; the evaluation table (``mani-assembly evaluate``) is.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # noqa: E402


def read_scalars(run_dir: Path, tag: str) -> tuple[list[int], list[float]]:
    """(steps, values) of one scalar tag over all event files of a run folder, in step order."""
    points: dict[int, float] = {}
    for events in sorted(run_dir.glob("events.out.tfevents.*")):
        acc = EventAccumulator(str(events), size_guidance={"scalars": 0})
        acc.Reload()
        if tag in acc.Tags()["scalars"]:
            points.update({e.step: e.value for e in acc.Scalars(tag)})
    steps = sorted(points)
    return steps, [points[s] for s in steps]


def plot(runs: list[Path], out: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 4))
    level_ax = None
    for run in runs:
        steps, success = read_scalars(run, "charts/success_once")
        if not steps:
            raise SystemExit(f"{run}: no charts/success_once scalars (not a PPO run folder?)")
        (line,) = ax.plot(steps, success, label=run.name)
        lsteps, level = read_scalars(run, "charts/curriculum_lower_bound")
        if lsteps and max(level) > 0:
            level_ax = level_ax or ax.twinx()
            level_ax.plot(lsteps, level, "--", color=line.get_color(), label=f"{run.name}: curriculum lower bound")
            level_ax.set_ylabel("curriculum lower bound (fraction of the path)")
            level_ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("training success (last 100 episodes)")
    ax.set_ylim(-0.03, 1.03)  # a run stuck at 0 stays visible above the axis
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    if level_ax is not None:
        level_ax.legend(loc="lower right", fontsize=8)
    ax.set_title("FMBPegInsert-v1, all 8 pegs, 4 mm / 4° in-hand error")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="run folders (with TensorBoard event files)")
    parser.add_argument("--out", type=Path, default=Path("baselines/checkpoints/learning_curves.png"))
    args = parser.parse_args(argv)
    plot(args.runs, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
