"""An assembly modelled with manifold3d booleans as a CAD user would (not by our generator), exported part-local in
mm with zero clearance: planned end to end with exact pieces for the plate and the pins from its collision.json and
exact plane-split pieces, through the gate, for the channel and the bracket, and checked; where the exact method is
not allowed (``max_pieces=1``) and the plate goes to CoACD, CoACD stops with an error naming the plate, the pin it
intrudes into and the place. Then every step of the plan inserts in AssemblyStep-v1 with zero-noise motion tracking:
the user's CAD -> plan -> task path."""

from __future__ import annotations

import pytest
from _tasks import assert_every_step_inserts

from mani_assembly.geometry import load_pieces
from mani_assembly.plans import load_plan
from planners.check import check_plan
from planners.examples import export_bracket
from planners.part_input import PlanInputError
from planners.parts import load_parts
from planners.pipeline import plan_assembly
from planners.summary import PlanWarning


@pytest.fixture(scope="module")
def bracket_plan(tmp_path_factory):
    root = tmp_path_factory.mktemp("bracket")
    folder = export_bracket(root / "cad", seed=1)
    gate: list = []
    parts = load_parts(folder, "mm", clearance=0.0005, cache_dir=root / "cache", report=gate)
    with pytest.warns(PlanWarning, match=r"\(channel\) engages 0\.00 mm .*a placement, not an insertion"):
        summary = plan_assembly(
            folder,
            root / "plan",
            units="mm",
            name="bracket",
            clearance=0.0005,
            cache_dir=root / "cache",
            progress=False,
        )
    return root / "plan", parts, gate, summary


def test_bracket_plans_end_to_end_and_checks(bracket_plan):
    plan_dir, parts, gate, summary = bracket_plan
    sources = {p.name: p.pieces_source for p in parts}
    assert all(sources[n] == "collision.json+clearance 0.5 mm" for n in ("plate", "pin_left", "pin_right"))
    assert all(sources[n] == "exact+clearance 0.5 mm" for n in ("bracket", "channel"))
    assert {g.part.split("'")[1] for g in gate} == {"bracket", "channel"}
    assert all(g.method == "exact" and g.min_gap >= 0.8 * 0.00025 and g.volume_error <= 0.02 for g in gate)
    assert sorted(summary["sequence"]) == sorted(sources) and summary["reference_ratio"] > 0
    kinds = {s["part"]: s["kind"] for s in summary["steps"]}  # the channel rests on the plate; the rest go in
    assert kinds == {"pin_left": "insertion", "pin_right": "insertion", "channel": "placement", "bracket": "insertion"}
    plan = load_plan(plan_dir)
    assert plan.clearance_m == 0.0005 and len(plan.steps) == 4
    assert load_pieces(plan.collision)[1]["pcm"] is False  # exact many-piece bodies: PCM off, as in the planner
    report = check_plan(plan_dir)
    assert report.checks["insertion paths"] == 4 and report.checks["fixtures (drop + lift)"] == 5


def test_every_bracket_step_inserts_in_assembly_step(bracket_plan):
    assert_every_step_inserts(bracket_plan[0])


def test_bracket_without_exact_plate_pieces_names_the_plate(tmp_path):
    folder = export_bracket(tmp_path / "cad", seed=1, segments=16, exact=())
    with pytest.raises(
        PlanInputError,
        match=r"plate\.stl \(part 'plate'\): CoACD pieces fail the gate .*a piece intrudes into 'pin_\w+' at "
        r"\(-?\d+\.\d+, -?\d+\.\d+, -?\d+\.\d+\) mm .*the exact method did not apply: .*--max-pieces",
    ):
        load_parts(folder, "mm", clearance=0.0005, cache_dir=tmp_path / "cache", coacd_seconds=1.0, max_pieces=1)
