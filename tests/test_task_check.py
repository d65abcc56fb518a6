"""The task check that ends ``mani-assembly plan``: on a peg through a block (two parts, 1 CPU s to plan) it inserts
the one step on every seed and completes the whole ``Assembly-v1`` rollout, so the command exits 0 and prints the
table; ``--no-task-check`` plans without it, writing no ``task_check.json`` and importing neither torch nor
ManiSkill. The slider assembly's check, and a broken plan's, are in ``tests/test_real_cad.py``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from planners.cli import main as plan_main
from planners.examples import peg_and_block, write_case

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_plan_proves_its_step_and_its_rollout(tmp_path, capsys):
    folder = write_case(tmp_path / "peg_cad", peg_and_block())
    assert plan_main([str(folder), "--out", str(tmp_path / "plan"), "--quiet"]) == 0
    doc = json.loads((tmp_path / "plan" / "task_check.json").read_text())
    (step,) = doc["steps"]
    assert (step["moving"], step["inserted"], step["episodes"], step["failure"]) == ("peg", 3, 3, None)
    assert step["engaged_mm"] > 15.0 and step["kind"] == "insertion"
    assert doc["rollout"]["whole_success"] and doc["rollout"]["failure"] is None and doc["passed"]
    out = capsys.readouterr().out
    assert "task check of peg_cad" in out and "   0  peg   3/3" in out
    assert "whole assembly (Assembly-v1, two Pandas, zero error, seed 0): assembled, 1 insertions" in out


def test_no_task_check_plans_without_the_simulator(tmp_path):
    folder = write_case(tmp_path / "peg_cad", peg_and_block())
    code = (
        "import atexit, sys\n"
        "atexit.register(lambda: print('LOADED', [m for m in ('torch', 'mani_skill') if m in sys.modules]))\n"
        "from mani_assembly.cli import main\n"
        f"sys.exit(main(['plan', {str(folder)!r}, '--out', {str(tmp_path / 'plan')!r}, '--quiet', '--no-task-check']))"
    )
    run = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert (tmp_path / "plan" / "plan.json").is_file() and not (tmp_path / "plan" / "task_check.json").exists()
    assert "LOADED []" in run.stdout and "task check" not in run.stdout
