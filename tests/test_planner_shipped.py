"""The shipped plans (tasks/<assembly>/plan.json): each passes ``mani-assembly plan check`` from its files alone, loads
through :func:`mani_assembly.plans.load_plan`, and a corrupted copy fails with the step named; a transit that
passes closer to what the other arm holds than the planner keeps fails it too."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

from mani_assembly.cad.assemblies import ASSEMBLY_NAMES
from mani_assembly.paths import assets_dir, tasks_dir
from mani_assembly.plans import load_plan
from planners.check import PlanCheckError, check_plan
from planners.motion import (
    CLEARANCE_SLOPE_M_PER_RAD,
    END_CLEARANCE_FRACTION,
    NEAR_END_RAD,
    TRANSIT_CLEARANCE_M,
    required_clearance,
)

SHIPPED = [n for n in ASSEMBLY_NAMES if (tasks_dir() / n / "plan.json").is_file()]


def test_all_six_plans_are_shipped():
    assert SHIPPED == list(ASSEMBLY_NAMES)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_plan_passes_the_check(name):
    report = check_plan(name)
    plan = load_plan(name)
    assert len(plan.parts) == len(plan.steps) + 1
    assert report.checks["parts"] == len(plan.parts)
    assert report.checks["insertion paths"] == len(plan.steps)
    assert report.checks["fixtures (drop + lift)"] == len(plan.parts)
    raw = json.loads((tasks_dir() / name / "plan.json").read_text())
    assert raw["schema_version"] == 1 and raw["units"] == "m"
    for p in raw["parts"]:  # the meshes are the shipped assets, re-plannable with `plan assets/<name>/parts`
        mesh = (tasks_dir() / name / p["mesh"]).resolve()
        assert mesh.parent == (assets_dir() / name / "parts").resolve() and mesh.is_file()


def _copy_plan(tmp_path, name: str) -> tuple[dict, Path]:
    """A copy of a shipped plan in ``tmp_path`` (its document and where it is written), checking against the same
    assets through absolute references."""
    src = tasks_dir() / name
    plan = json.loads((src / "plan.json").read_text())
    shutil.copytree(src / "fixtures", tmp_path / "fixtures")
    plan["collision"] = str((src / plan["collision"]).resolve())
    plan["workcell"] = str((src / plan["workcell"]).resolve())
    for p in plan["parts"]:
        p["mesh"] = str((src / p["mesh"]).resolve())
    copy = tmp_path / "plan.json"
    copy.write_text(json.dumps(plan))
    return plan, copy


def test_corrupted_plan_names_the_failing_step(tmp_path):
    plan, copy = _copy_plan(tmp_path, SHIPPED[0])
    check_plan(tmp_path, stability=False, fixtures=False)  # the copy itself is fine
    insert = next(s for s in plan["steps"][1]["segments"] if s["kind"] == "insert")
    insert["q"][0][0] += 0.3  # the inserting arm's first joint off the planned path
    copy.write_text(json.dumps(plan))
    moving = plan["steps"][1]["moving"]
    with pytest.raises(PlanCheckError, match=rf"step 1 \({moving}\): inserter FK is .* off the path"):
        check_plan(tmp_path, stability=False, fixtures=False)


def test_bring_your_own_cad_in_mm(tmp_path):
    """Meshes in millimetres (exact pieces in metres beside them): the plan records the mesh scale, and the plan
    check, reading the meshes back, passes."""
    from planners.examples import peg_and_block, write_case
    from planners.pipeline import plan_assembly

    folder = write_case(tmp_path / "cad", peg_and_block())
    for f in folder.glob("*.obj"):
        mesh = trimesh.load(f, force="mesh", process=False)
        mesh.apply_scale(1000.0)
        mesh.export(folder / f"{f.stem}.stl")
        f.unlink()
    summary = plan_assembly(folder, tmp_path / "plan", units="mm", progress=False)
    assert summary["sequence"] == ["block", "peg"]
    plan = json.loads((tmp_path / "plan" / "plan.json").read_text())
    assert {p["mesh_scale"] for p in plan["parts"]} == {0.001}
    assert load_plan(tmp_path / "plan").parts[0].mesh_scale == 0.001
    check_plan(tmp_path / "plan")


def test_a_transit_closer_than_the_plan_keeps_fails_the_check(tmp_path):
    """The re-planned toy car states the clearance its transits keep from the holding arm and the chassis it holds
    (10 mm away from their ends); a copy that claims 200 mm fails the check, naming the first transit that passes
    closer and by how much. (Before the planner kept it, the first transfer passed 0.9 mm from the chassis, and the
    simulated finger hit it with 83 N.)"""
    plan, copy = _copy_plan(tmp_path, "toy_car")
    assert plan["transit_clearance_m"] == TRANSIT_CLEARANCE_M
    check_plan(tmp_path, stability=False, fixtures=False)
    plan["transit_clearance_m"] = 0.2
    copy.write_text(json.dumps(plan))
    with pytest.raises(PlanCheckError, match=r"step 0 \(wheel_rear_right\): inserter (to_pick|transfer) passes .* mm "):
        check_plan(tmp_path, stability=False, fixtures=False)


def test_the_transit_clearance_ramps_down_to_a_fraction_of_each_ends_own():
    start, goal = np.zeros(7), np.full(7, 2.0)
    at_start, at_goal = 0.004, 0.03  # 4 mm at a release, 30 mm at a pre-insertion
    assert required_clearance(start, start, goal, at_start, at_goal) == END_CLEARANCE_FRACTION * at_start
    # half of the pre-insertion's 30 mm is more than the clearance: the clearance (half of it, 5 mm, let the plumber
    # block's cap dip to 7.1 mm of the base, which stood 3.5 mm off in the simulator: 34 N)
    assert required_clearance(goal, start, goal, at_start, at_goal) == TRANSIT_CLEARANCE_M
    assert required_clearance(goal, start, goal, at_start, 0.012) == pytest.approx(END_CLEARANCE_FRACTION * 0.012)
    ramp = required_clearance(np.full(7, NEAR_END_RAD + 0.1), start, goal, at_start, at_goal)
    assert ramp == pytest.approx(0.1 * CLEARANCE_SLOPE_M_PER_RAD)
    assert required_clearance(np.full(7, 1.0), start, goal, at_start, at_goal) == TRANSIT_CLEARANCE_M
