"""The shipped plans (tasks/<assembly>/plan.json): each passes ``mani-assembly plan check`` from its files alone, loads
through :func:`mani_assembly.plans.load_plan`, and a corrupted copy fails with the step named."""

from __future__ import annotations

import json
import shutil

import pytest
import trimesh

from mani_assembly.cad.assemblies import ASSEMBLY_NAMES
from mani_assembly.paths import assets_dir, tasks_dir
from mani_assembly.plans import load_plan
from planners.check import PlanCheckError, check_plan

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


def test_corrupted_plan_names_the_failing_step(tmp_path):
    name = SHIPPED[0]
    src = tasks_dir() / name
    plan = json.loads((src / "plan.json").read_text())
    shutil.copytree(src / "fixtures", tmp_path / "fixtures")
    # absolute references, so that the copy checks against the same assets
    plan["collision"] = str((src / plan["collision"]).resolve())
    plan["workcell"] = str((src / plan["workcell"]).resolve())
    for p in plan["parts"]:
        p["mesh"] = str((src / p["mesh"]).resolve())
    check_plan_copy = tmp_path / "plan.json"
    check_plan_copy.write_text(json.dumps(plan))
    check_plan(tmp_path, stability=False, fixtures=False)  # the copy itself is fine
    insert = next(s for s in plan["steps"][1]["segments"] if s["kind"] == "insert")
    insert["q"][0][0] += 0.3  # the inserting arm's first joint off the planned path
    check_plan_copy.write_text(json.dumps(plan))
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
