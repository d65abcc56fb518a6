"""``mani-assembly bench --imports``: what the light entry points cost to start, as a ratio to ``import numpy``.

Each command runs in a fresh interpreter, interleaved with the reference ``python -c "import numpy"`` so that machine
noise hits both alike; medians of wall time are reported, and the ratio to the reference median.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from pathlib import Path

REFERENCE = "import numpy"
REPO = Path(__file__).resolve().parents[2]

COMMANDS: dict[str, list[str]] = {
    REFERENCE: ["-c", "import numpy"],
    "import mani_assembly": ["-c", "import mani_assembly"],
    "mani-assembly --help": ["-m", "mani_assembly.cli", "--help"],
    "mani-assembly plan --help": ["-m", "mani_assembly.cli", "plan", "--help"],
    "leaderboard/build.py --help": [str(REPO / "leaderboard" / "build.py"), "--help"],
    "import mani_assembly.envs": ["-c", "import mani_assembly.envs"],
}


def run_import_benchmark(rounds: int = 5, python: str = sys.executable) -> dict:
    """Median wall seconds of each command over ``rounds`` interleaved runs, and the ratio to ``import numpy``."""
    times: dict[str, list[float]] = {name: [] for name in COMMANDS}
    for _ in range(rounds):
        for name, argv in COMMANDS.items():
            start = time.perf_counter()
            subprocess.run([python, *argv], check=True, capture_output=True)
            times[name].append(time.perf_counter() - start)
    reference = statistics.median(times[REFERENCE])
    return {
        "rounds": rounds,
        "reference": REFERENCE,
        "commands": {
            name: {"median_s": statistics.median(t), "ratio": statistics.median(t) / reference}
            for name, t in times.items()
        },
    }
