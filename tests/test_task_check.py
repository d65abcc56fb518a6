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


def test_a_stall_only_in_the_whole_rollout_is_named_as_stacked_clearance_not_a_bug():
    from mani_assembly.evaluation.task_check import failure_message

    steps = [{"step": k, "moving": m, "inserted": 3, "episodes": 3, "failure": None} for k, m in enumerate("ab")]
    seated = {"cap": {"position_mm": 0.17, "angle_deg": 0.05}, "shaft": {"position_mm": 0.02, "angle_deg": 0.01}}
    stalled = {"step": 1, "reason": "insertion_stuck", "detail": "depth 0.2 mm of 39.4, lateral 6.0 mm"}
    rollout = {"whole_success": False, "failure": stalled, "seated_errors": seated}
    doc = {"assembly": "x", "steps": steps, "rollout": rollout, "clearance_m": 0.0005}
    message = failure_message(doc, "t.json")
    assert "clearances stack" in message and "cap 0.17 mm / 0.05 deg, shaft 0.02 mm" in message
    assert "the plan's clearance: 0.50 mm a side" in message
    assert "--clearance" in message and "a planner or physics-piece bug" not in message
    steps[0].update(inserted=2, failure="seed 1: depth 0.1 mm")  # a step that fails alone: a bug to report
    assert "a planner or physics-piece bug: please report it with t.json" in failure_message(doc, "t.json")
    doc["steps"][0].update(inserted=3, failure=None)
    doc["rollout"]["failure"] = {"step": 0, "reason": "grasp_missed", "detail": "0 fingers touching"}
    assert "please report it" in failure_message(doc, "t.json") and "stack" not in failure_message(doc, "t.json")
    assert failure_message({**doc, "rollout": {"whole_success": True, "failure": None}}, "t.json") is None
