"""A user's concave CAD with touching faces, planned as it comes: :func:`planners.examples.slider_assembly` (a base with
a channel and two blind holes, two pins, a slider with two through holes over the pins; manifold3d booleans, mm,
every hole exactly its pin's size), exported part-local with no collision pieces. Every part gets exact pieces (plane
splits) with the default clearance made where the parts meet; the plan passes ``plan check``, every step is an
insertion on the exact solids, and the task check that ends ``mani-assembly plan`` inserts every step in
AssemblyStep-v1 with zero-noise motion tracking on every seed; a plan whose part pose is off fails it there."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from mani_assembly.plans import load_plan
from planners.check import check_plan
from planners.examples import export_slider, stacked_boxes, write_case
from planners.parts import load_parts
from planners.summary import step_engagement


@pytest.fixture(scope="module")
def slider_run(tmp_path_factory):
    """``mani-assembly plan`` on the exported CAD, the task check included: the plan folder, the exit status and
    what it printed. In a fresh process, as a user runs it: OMPL's generator is seeded once per process, so in this
    one the paths would depend on what the tests before it planned (and the rollout did, pass or fail)."""
    root = tmp_path_factory.mktemp("slider")
    folder = export_slider(root / "cad", seed=1)
    cmd = [sys.executable, "-m", "mani_assembly.cli", "plan", str(folder), "--units", "mm", "--name", "slider"]
    run = subprocess.run([*cmd, "--out", str(root / "plan"), "--quiet"], capture_output=True, text=True, timeout=900)
    return SimpleNamespace(plan=root / "plan", rc=run.returncode, stdout=run.stdout, stderr=run.stderr)


@pytest.fixture(scope="module")
def slider_plan(slider_run):
    return slider_run.plan, load_plan(slider_run.plan).raw["summary"]


@pytest.mark.slow
def test_touching_face_cad_plans_with_exact_pieces_and_checks(slider_plan):
    plan_dir, summary = slider_plan
    gate = {g["part"].split("'")[1]: g for g in summary["collision_gate"]}
    assert sorted(gate) == ["base", "pin_left", "pin_right", "slider"]
    assert all(g["method"] == "exact" and g["min_gap_m"] >= 0.8 * 0.00025 for g in gate.values())
    assert gate["pin_left"]["pieces"] == 1 and gate["base"]["pieces"] <= 80 and gate["slider"]["pieces"] <= 80
    assert [s["kind"] for s in summary["steps"]] == ["insertion"] * 3
    assert all(s["engaged_mm"] >= 10.0 for s in summary["steps"])  # pins 20 mm through the slider, 12 mm in the base
    plan = load_plan(plan_dir)
    assert plan.clearance_m == 0.0005 and len(plan.steps) == 3
    report = check_plan(plan_dir)
    assert report.checks["insertion paths"] == 3 and report.checks["fixtures (drop + lift)"] == 4


@pytest.mark.slow
def test_plan_ends_with_a_task_check_that_inserts_every_step(slider_run):
    doc = json.loads((slider_run.plan / "task_check.json").read_text())
    summary = load_plan(slider_run.plan).raw["summary"]
    assert doc["assembly"] == "slider" and doc["protocol"]["steps"]["seeds"] == [0, 1, 2]
    assert doc["protocol"]["steps"]["robot"] == "floating_panda_gripper" and doc["protocol"]["steps"]["noise"] == 0
    assert [s["moving"] for s in doc["steps"]] == ["pin_right", "pin_left", "base"]
    for row, planned in zip(doc["steps"], summary["steps"], strict=True):
        assert (row["inserted"], row["episodes"], row["outcomes"], row["failure"]) == (3, 3, [1, 1, 1], None), row
        assert row["engaged_mm"] == planned["engaged_mm"] and row["kind"] == "insertion"
        assert all(e["depth_mm"] >= e["need_depth_mm"] and e["lateral_mm"] <= 2.0 for e in row["ends"])
    assert doc["cpu_seconds"] > 0 and doc["rollout"]["steps"][0]["moving"] == "pin_right"
    assert doc["passed"] == bool(doc["rollout"]["whole_success"]) and slider_run.rc == (0 if doc["passed"] else 1)
    table = slider_run.stdout[slider_run.stdout.index("task check of slider") :]
    assert "   2  base       3/3            11.86" in table and "whole assembly (Assembly-v1" in table


@pytest.mark.slow
def test_the_whole_slider_rollout_completes(slider_run):
    """Planned from its touching-face CAD, the slider's whole zero-error rollout completes. It jammed pin_right at
    step 0 while the motion tracker's contact mode turned on in free space (tests/test_tracker_stall.py); then, with
    gravity on the carried parts and the transfer the transit clearance re-planned, pin_left stopped 0.9 mm in and
    drifted 5.6 mm off the axis (a strict expected failure here). It completes again since moves are held at their
    paths' corners and the inserting arm holds where a part seated (docs/assembly.md); joint 6 is still on its limit
    at step 0's insertion (docs/planning.md, 'The task check'), so the margin is thin."""
    doc = json.loads((slider_run.plan / "task_check.json").read_text())
    assert doc["rollout"]["whole_success"], doc["rollout"]["failure"]


@pytest.mark.slow
def test_a_part_posed_off_its_holes_fails_the_task_check_at_its_step(slider_run, tmp_path, capsys):
    """The base moved 3 mm across its insertion path in a copy of the plan: its holes miss the pins, so step 2 fails
    with where it stopped, and the check exits 1 naming the step as a bug to report."""
    from mani_assembly.evaluation.task_check import report_task_check

    broken = tmp_path / "broken"
    shutil.copytree(slider_run.plan, broken)
    doc = json.loads((broken / "plan.json").read_text())
    next(p for p in doc["parts"] if p["name"] == "base")["assembled_pose"][1] += 0.003  # across the +x path
    (broken / "plan.json").write_text(json.dumps(doc))
    assert report_task_check(broken, seeds=1, rollout=False, progress=False) == 1
    result = json.loads((broken / "task_check.json").read_text())
    assert [s["inserted"] for s in result["steps"]] == [1, 1, 0] and not result["passed"]
    assert result["steps"][2]["failure"].startswith("not inserted within 100 control steps (seed 0: stopped")
    err = capsys.readouterr().err
    assert "task check FAILED for slider: step 2 (base) inserted 0/1" in err and "planner or physics-piece bug" in err


def test_a_box_set_on_another_is_a_placement(tmp_path):
    parts = load_parts(write_case(tmp_path / "boxes", stacked_boxes()), "m")
    step = SimpleNamespace(part="top", into=frozenset({"bottom"}), direction=np.array([0.0, 0.0, -1.0]), length=0.03)
    assert step_engagement(parts, [step], np.eye(4)) == [0.0]
