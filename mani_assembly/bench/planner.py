"""``mani-assembly bench --planner``: planning cost in CPU seconds and as a ratio to a fixed reference workload.

Each assembly is planned in a fresh process (``mani-assembly plan assets/<name>/parts --out <tmp> --no-task-check``),
which times :func:`planners.reference.reference_cpu_seconds` first in the same process; the ratio (planning CPU s /
reference CPU s) is what to compare between machines and under load, the CPU seconds what to compare against the
goals (:data:`CPU_GOALS`). With several rounds the assemblies are planned round-robin, so that a change of machine
load spreads over all of them, and each row gives the median round and every round's CPU seconds.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

DEFAULT_ASSEMBLIES = ("plumber_block", "drone")
CPU_GOALS = {"drone": 30.0}
"""Planning CPU seconds per assembly the planner aims at on a quiet machine; :data:`DEFAULT_CPU_GOAL` for the rest."""
DEFAULT_CPU_GOAL = 15.0


def cpu_goal(name: str) -> float:
    return CPU_GOALS.get(name, DEFAULT_CPU_GOAL)


def _plan_once(python: str, name: str, out: Path) -> dict:
    from mani_assembly.paths import assets_dir

    cmd = [python, "-m", "mani_assembly.cli", "plan", str(assets_dir() / name / "parts"), "--out", str(out)]
    subprocess.run([*cmd, "--quiet", "--no-task-check"], check=True, capture_output=True)
    return json.loads((out / "plan.json").read_text())["summary"]


def run_planner_benchmark(
    assemblies: tuple[str, ...] = DEFAULT_ASSEMBLIES, python: str = sys.executable, rounds: int = 1
) -> dict:
    """Plan each assembly ``rounds`` times into a temporary folder; returns per assembly the median round's CPU
    seconds (by stage), wall seconds, reference CPU seconds and ratio, every round's CPU seconds, and the goal."""
    runs: dict[str, list[dict]] = {name: [] for name in assemblies}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(rounds):
            for name in assemblies:
                runs[name].append(_plan_once(python, name, Path(tmp) / f"{name}_{k}"))
    rows = {}
    for name, summaries in runs.items():
        totals = [s["cpu_seconds"]["total"] for s in summaries]
        median = statistics.median_low(totals)
        summary = summaries[totals.index(median)]
        rows[name] = {
            "parts": summary["parts"],
            "evaluations": summary["evaluations"],
            "cpu_seconds": summary["cpu_seconds"],
            "cpu_seconds_rounds": totals,
            "wall_seconds": summary["seconds"]["total"],
            "reference_cpu_seconds": summary.get("reference_cpu_seconds"),
            "ratio": summary.get("reference_ratio"),
            "cpu_goal": cpu_goal(name),
        }
    return {"reference": "planners.reference.reference_workload", "rounds": rounds, "assemblies": rows}
