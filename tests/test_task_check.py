"""The task check that ends ``mani-assembly plan``: on a peg through a block (two parts, 1 CPU s to plan) it inserts
the one step on every seed and completes the whole ``Assembly-v1`` rollout, so the command exits 0 and prints the
table, and ``mani-assembly demo-steps`` draws the step; ``--no-task-check`` plans without it, writing no
``task_check.json`` and importing neither torch nor ManiSkill. The slider assembly's check, and a broken plan's, are
in ``tests/test_real_cad.py``."""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from planners.cli import main as plan_main
from planners.examples import peg_and_block, write_case

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def peg_run(tmp_path_factory):
    """``mani-assembly plan`` on the peg and block, its task check included: the plan folder, exit status, output."""
    root = tmp_path_factory.mktemp("peg")
    folder = write_case(root / "peg_cad", peg_and_block())
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = plan_main([str(folder), "--out", str(root / "plan"), "--quiet"])
    return SimpleNamespace(plan=root / "plan", rc=rc, stdout=out.getvalue())


@pytest.mark.slow
def test_plan_proves_its_step_and_its_rollout(peg_run):
    assert peg_run.rc == 0
    doc = json.loads((peg_run.plan / "task_check.json").read_text())
    (step,) = doc["steps"]
    assert (step["moving"], step["inserted"], step["episodes"], step["failure"]) == ("peg", 3, 3, None)
    assert step["engaged_mm"] > 15.0 and step["kind"] == "insertion"
    assert doc["rollout"]["whole_success"] and doc["rollout"]["failure"] is None and doc["passed"]
    assert "task check of peg_cad" in peg_run.stdout and "   0  peg   3/3" in peg_run.stdout
    assert "whole assembly (Assembly-v1, two Pandas, zero error, seed 0): assembled, 1 insertions" in peg_run.stdout


@pytest.mark.slow
def test_demo_steps_draws_every_step_at_its_start_and_end(peg_run, tmp_path, capsys):
    imageio = pytest.importorskip("imageio.v2")
    from mani_assembly.cli import main

    picture = tmp_path / "steps.png"
    args = ["demo-steps", str(peg_run.plan), "--out", str(picture), "--width", "160", "--height", "120"]
    assert main(args) == 0
    assert imageio.imread(picture).shape[:2] == (240, 160)  # one step: its first frame above its last
    assert "step 0 peg: inserted" in capsys.readouterr().out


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
