"""Light entry points stay light: the planner, ``plan check``, the CLI's help (the noise-mode choices come from the
torch-free ``mani_assembly.protocol``), a refused ``evaluate`` protocol and the leaderboard import neither
torch nor ManiSkill; only ``import mani_assembly.envs`` registers the tasks (ManiSkill's own convention)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "sapien", "mani_skill")

# Run the entry point in a fresh interpreter; at exit (also after argparse's SystemExit) print what got imported.
PROBE = """
import atexit, json, sys, runpy
atexit.register(lambda: print("MODULES=" + json.dumps([m for m in {heavy!r} if m in sys.modules])))
sys.argv = {argv!r}
{body}
"""


def _loaded(argv: list[str], body: str) -> list[str]:
    code = PROBE.format(heavy=HEAVY, argv=argv, body=body)
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    line = [x for x in out.stdout.splitlines() if x.startswith("MODULES=")]
    assert line, out.stdout[-2000:] + out.stderr[-2000:]
    return json.loads(line[-1][len("MODULES=") :])


CLI = "from mani_assembly.cli import main\nsys.exit(main(sys.argv[1:]))"


@pytest.mark.parametrize(
    "argv, body",
    [
        (["python"], "import mani_assembly"),
        (["mani-assembly", "--help"], CLI),
        (["mani-assembly", "plan", "--help"], CLI),
        (["mani-assembly", "plan", "check", "--help"], CLI),
        (["mani-assembly", "rollout", "--help"], CLI),
        (["mani-assembly", "demo", "--help"], CLI),
        (["mani-assembly", "evaluate", "--suite", "fmb", "--policy", "motion_tracking", "--noise-mode", "both"], CLI),
        (["build.py", "--help"], "runpy.run_path('leaderboard/build.py', run_name='__main__')"),
    ],
    ids=[
        "import",
        "cli-help",
        "plan-help",
        "plan-check-help",
        "rollout-help",
        "demo-help",
        "evaluate-refuses-a-bad-noise-mode",
        "leaderboard-help",
    ],
)
def test_entry_point_imports_no_simulator(argv, body):
    assert _loaded(argv, body) == []


def test_leaderboard_build_imports_no_simulator(tmp_path):
    body = "runpy.run_path('leaderboard/build.py', run_name='__main__')"
    assert _loaded(["build.py", "--out", str(tmp_path / "LEADERBOARD.md")], body) == []


def test_plan_check_imports_neither_torch_nor_maniskill():
    """``plan check`` simulates the planned stability checks, so it imports SAPIEN (PhysX) there, and nothing more."""
    loaded = _loaded(["mani-assembly", "plan", "check", "plumber_block"], CLI)
    assert "torch" not in loaded and "mani_skill" not in loaded, loaded


def test_envs_are_registered_by_importing_mani_assembly_envs():
    code = (
        "import gymnasium as gym, mani_assembly\n"
        "try:\n    gym.make('FMBPegInsert-v1')\nexcept gym.error.NameNotFound as e:\n    print('NOTFOUND', e)\n"
        "env = gym.make('mani_assembly.envs:FMBPegInsert-v1', peg='round', robot_uids='floating_panda_gripper')\n"
        "print('MADE', env.unwrapped.spec.id)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert "NOTFOUND" in out.stdout and "FMBPegInsert" in out.stdout, out.stdout + out.stderr[-2000:]
    assert "MADE FMBPegInsert-v1" in out.stdout, out.stdout + out.stderr[-2000:]


def test_the_heavy_packages_are_imported_from_bytecode():
    """The suite starts dozens of interpreters (workers, training runs, CLI calls). Where PYTHONDONTWRITEBYTECODE is
    set nothing caches a compiled module, so the install compiles them (scripts/bootstrap.sh): without it each
    interpreter compiled torch and ManiSkill again, about 13 s each here."""
    import importlib.util

    for name in HEAVY:
        source = importlib.util.find_spec(name).origin
        compiled = Path(importlib.util.cache_from_source(source))
        assert compiled.exists(), f"{name} has no bytecode ({compiled}): run scripts/bootstrap.sh"
