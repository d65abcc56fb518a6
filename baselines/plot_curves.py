"""Learning curves of PPO runs from their TensorBoard logs: training success vs environment steps.

    python baselines/plot_curves.py runs/t1/global_seed1 runs/t1/equiv_guided_seed{1,2,3} ... \
        --out baselines/checkpoints/learning_curves.png

Runs whose folder names differ only by ``_seed<k>`` are one group: its mean over the seeds is drawn with a band from
the lowest to the highest seed (on the steps all of them reached); a group of one run is a plain line. A run that
was stopped and continued (``--resume``) has a marker where it continued (``charts/resumed_at``).

Beside the figure it writes the curves it drew (``<out>`` with suffix ``.json``, tens of KB a run). Run folders are
not kept (``runs/`` is ignored by git), so commit that file with the figure: passing it in place of run folders
redraws the figure, or adds its runs to a new one.

The training success is measured on the episodes each run trains on: for ``equiv_guided`` those start along the
path above the curriculum's lower bound (drawn dashed on a second axis), so its curve is not comparable to
evaluation from the pre-insertion pose; the evaluation table (``mani-assembly evaluate``) is.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # noqa: E402


def read_scalars(run_dir: Path, tags: tuple[str, ...]) -> dict[str, tuple[list[int], list[float]]]:
    """``tag -> (steps, values)`` in step order, for each of ``tags``, over all event files of a run folder (each file
    read once)."""
    points: dict[str, dict[int, float]] = {tag: {} for tag in tags}
    for events in sorted(run_dir.glob("events.out.tfevents.*")):
        acc = EventAccumulator(str(events), size_guidance={"scalars": 0})
        acc.Reload()
        present = acc.Tags()["scalars"]
        for tag in tags:
            if tag in present:
                points[tag].update({e.step: e.value for e in acc.Scalars(tag)})
    return {tag: (sorted(p), [p[s] for s in sorted(p)]) for tag, p in points.items()}


def read_run(run_dir: Path) -> dict:
    """The curves of one run folder that the figure draws: ``{"name", "success", "resumed_at", "curriculum"}``, each
    curve a ``[steps, values]`` pair (``resumed_at``: the steps where the run was continued)."""
    scalars = read_scalars(run_dir, ("charts/success_once", "charts/resumed_at", "charts/curriculum_lower_bound"))
    success = scalars["charts/success_once"]
    if not success[0]:
        raise SystemExit(f"{run_dir}: no charts/success_once scalars (not a PPO run folder?)")
    return {
        "name": run_dir.name,
        "success": list(success),
        "resumed_at": scalars["charts/resumed_at"][0],
        "curriculum": list(scalars["charts/curriculum_lower_bound"]),
    }


def load_runs(paths: list[Path]) -> list[dict]:
    """Runs from run folders (TensorBoard event files) or from a curves file written by :func:`plot` (``.json``), in
    the order given: a figure can be redrawn, and combined with new runs, after its run folders are gone."""
    runs = []
    for path in paths:
        if path.suffix == ".json":
            runs += json.loads(path.read_text())["runs"]
        else:
            runs.append(read_run(path))
    return runs


def group_runs(runs: list[dict]) -> dict[str, list[dict]]:
    """Runs by name without their ``_seed<k>`` part, in the order given."""
    groups: dict[str, list[dict]] = {}
    for run in runs:
        groups.setdefault(re.sub(r"_seed\d+$", "", run["name"]), []).append(run)
    return groups


def seed_band(curves: list[tuple[list[int], list[float]]]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(steps, mean, low, high)`` of several runs' curves on the steps of the first, up to where all have data."""
    end = min(steps[-1] for steps, _ in curves)
    grid = np.asarray([s for s in curves[0][0] if s <= end], dtype=float)
    values = np.stack([np.interp(grid, steps, vals) for steps, vals in curves])
    return grid, values.mean(0), values.min(0), values.max(0)


def plot(runs: list[dict], out: Path, title: str = "FMBPegInsert-v1, all 8 pegs, 4 mm / 4° pose error") -> None:
    """Draw ``runs`` (:func:`load_runs`) to ``out`` and write the curves drawn to ``out`` with suffix ``.json``."""
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    level_ax = None
    for name, members in group_runs(runs).items():
        curves = [tuple(run["success"]) for run in members]
        if len(curves) == 1:
            (line,) = ax.plot(*curves[0], label=name)
        else:
            grid, mean, low, high = seed_band(curves)
            (line,) = ax.plot(grid, mean, label=f"{name} (mean of {len(curves)} seeds, band: min-max)")
            ax.fill_between(grid, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
        for run in members:
            if run["resumed_at"]:
                steps, success = run["success"]
                resumed = run["resumed_at"]
                ax.plot(resumed, np.interp(resumed, steps, success), "o", color=line.get_color(), markersize=5)
        lsteps, level = members[0]["curriculum"]
        if lsteps and max(level) > 0:
            level_ax = level_ax or ax.twinx()
            level_ax.plot(lsteps, level, "--", color=line.get_color(), label=f"{members[0]['name']}: curriculum bound")
            level_ax.set_ylabel("curriculum lower bound (fraction of the path)")
            level_ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("training success (last 100 episodes)")
    ax.set_ylim(-0.03, 1.03)  # a run stuck at 0 stays visible above the axis
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=7)
    if level_ax is not None:
        level_ax.legend(loc="lower right", fontsize=7)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    data = out.with_suffix(".json")
    data.write_text(json.dumps({"runs": runs}, separators=(",", ":")) + "\n")
    print(f"wrote {out} and {data}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "runs", nargs="+", type=Path, help="run folders (with TensorBoard event files) or curves files (.json) of plot"
    )
    parser.add_argument("--out", type=Path, default=Path("baselines/checkpoints/learning_curves.png"))
    parser.add_argument("--title", default="FMBPegInsert-v1, all 8 pegs, 4 mm / 4° pose error")
    args = parser.parse_args(argv)
    plot(load_runs(args.runs), args.out, args.title)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
