"""``mani-assembly bench --planner``: planning cost in CPU seconds and as a ratio to a fixed reference workload.

Each assembly is planned in a fresh process (``mani-assembly plan assets/<name>/parts --out <tmp>``), which times
:func:`planners.reference.reference_cpu_seconds` first in the same process; the ratio (planning CPU s / reference CPU
s) is what to compare between machines and under load, the CPU seconds what to compare against the 60 s goal.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

DEFAULT_ASSEMBLIES = ("plumber_block", "drone")


def run_planner_benchmark(assemblies: tuple[str, ...] = DEFAULT_ASSEMBLIES, python: str = sys.executable) -> dict:
    """Plan each assembly into a temporary folder; returns per assembly CPU seconds, reference CPU seconds, ratio."""
    from mani_assembly.paths import assets_dir

    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in assemblies:
            out = Path(tmp) / name
            cmd = [python, "-m", "mani_assembly.cli", "plan", str(assets_dir() / name / "parts"), "--out", str(out)]
            subprocess.run([*cmd, "--quiet"], check=True, capture_output=True)
            summary = json.loads((out / "plan.json").read_text())["summary"]
            rows[name] = {
                "parts": summary["parts"],
                "evaluations": summary["evaluations"],
                "cpu_seconds": summary["cpu_seconds"],
                "wall_seconds": summary["seconds"]["total"],
                "reference_cpu_seconds": summary.get("reference_cpu_seconds"),
                "ratio": summary.get("reference_ratio"),
            }
    return {"reference": "planners.reference.reference_workload", "assemblies": rows}
