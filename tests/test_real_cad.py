"""A user's concave CAD with touching faces, planned as it comes: :func:`planners.examples.slider_assembly` (a base with
a channel and two blind holes, two pins, a slider with two through holes over the pins; manifold3d booleans, mm,
every hole exactly its pin's size), exported part-local with no collision pieces. Every part gets exact pieces (plane
splits) with the default clearance made where the parts meet; the plan passes ``plan check``, every step is an
insertion on the exact solids, and every step inserts in AssemblyStep-v1 with zero-noise motion tracking."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from _tasks import assert_every_step_inserts

from mani_assembly.plans import load_plan
from planners.check import check_plan
from planners.examples import export_slider, stacked_boxes, write_case
from planners.parts import load_parts
from planners.pipeline import plan_assembly, step_engagement


@pytest.fixture(scope="module")
def slider_plan(tmp_path_factory):
    root = tmp_path_factory.mktemp("slider")
    folder = export_slider(root / "cad", seed=1)
    summary = plan_assembly(folder, root / "plan", units="mm", name="slider", progress=False, reference=False)
    return root / "plan", summary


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
def test_every_slider_step_inserts_in_assembly_step(slider_plan):
    assert_every_step_inserts(slider_plan[0])


def test_a_box_set_on_another_is_a_placement(tmp_path):
    parts = load_parts(write_case(tmp_path / "boxes", stacked_boxes()), "m")
    step = SimpleNamespace(part="top", into=frozenset({"bottom"}), direction=np.array([0.0, 0.0, -1.0]), length=0.03)
    assert step_engagement(parts, [step], np.eye(4)) == [0.0]
