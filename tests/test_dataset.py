"""The shipped dataset release (``tasks/generated-v1``): indexed, carded, regenerable from its seed, and its steps
run as tasks; the build resumes from the rows it has written."""

from __future__ import annotations

import json
import shutil

import pytest
from _lock import assert_rebuild_matches

from mani_assembly.cad.assemblies import ASSEMBLY_NAMES, family_params, get_assembly, write_assembly_assets
from mani_assembly.plans import load_plan
from mani_assembly.plans.dataset import GENERATED_RELEASE, dataset_path, load_index, planned_rows
from mani_assembly.protocol import suites
from planners.dataset import CARD_FILE, ROWS_DIR, build, variant_params, write_card

PER_FAMILY = 10


@pytest.fixture(scope="module")
def release():
    folder = dataset_path(GENERATED_RELEASE)
    return folder, load_index(folder)


def test_release_has_ten_planned_assemblies_per_family_each_a_plan(release):
    folder, doc = release
    assert doc["release"] == GENERATED_RELEASE
    for family in ASSEMBLY_NAMES:
        rows = [r for r in planned_rows(doc) if r["family"] == family]
        assert len(rows) >= PER_FAMILY, family
        assert {r["split"] for r in rows} == {"train", "test"}, family
    for row in planned_rows(doc):
        plan = load_plan(folder / row["id"])  # the one plan reader
        assert plan.name == row["id"] and len(plan.steps) == row["steps"] == row["tracked_steps"]
        assert [p.name for p in plan.parts] and len(plan.parts) == row["parts"]
        check = json.loads((folder / row["id"] / "task_check.json").read_text())
        assert check["steps"] and all(s["failure"] is None for s in check["steps"])
    for row in doc["assemblies"]:
        if row["outcome"] != "planned":  # a failed variant keeps its row and its reason, not a folder
            assert row["gate"] and row["outcome"].startswith(row["gate"] + ":")
            assert not (folder / row["id"]).exists()


def test_variants_regenerate_from_the_seed(release, tmp_path):
    folder, doc = release
    for family in ASSEMBLY_NAMES:
        row = next(r for r in planned_rows(doc) if r["family"] == family)
        params = variant_params(family, row["index"], doc["seed"])
        assert params == family_params(family, row["parameters"])
        spec = get_assembly(family, params, row["id"])
        extra = {"family": family, "parameters": row["parameters"], "dataset_seed": doc["seed"]}
        write_assembly_assets(
            spec, tmp_path / row["id"], round(params.clearance * 1e-3, 9), lead_in=False, preview=False, extra=extra
        )
        rel = ["collision.json", "manifest.json", *(f"parts/{p.name}.obj" for p in spec.parts)]
        assert_rebuild_matches(folder / row["id"] / "cad", tmp_path / row["id"], rel)


def test_the_card_is_written_from_the_index(release, tmp_path):
    folder, doc = release
    text = write_card(tmp_path, doc)
    assert text == (folder / CARD_FILE).read_text()
    for family in ASSEMBLY_NAMES:
        assert f"| {family} |" in text
    assert (tmp_path / "histograms.png").stat().st_size > 1000


def test_generated_suite_is_the_held_out_steps_and_they_run(release):
    from mani_assembly.evaluation.runner import evaluate_task, task_env

    folder, doc = release
    tasks = suites()["generated"]
    test_ids = {r["id"] for r in planned_rows(doc, split="test")}
    assert {t.split("/")[1] for t in tasks} == test_ids and len(test_ids) >= len(ASSEMBLY_NAMES)
    env_id, kwargs = task_env(tasks[0])
    assert env_id == "AssemblyStep-v1" and load_plan(kwargs["plan"]).name == tasks[0].split("/")[1]
    row = evaluate_task(
        tasks[0], "motion_tracking", 1, "floating_panda_gripper", 0.0, None, until_success=True, preset="plan"
    )
    assert row["once"] == 1


def test_a_stopped_build_resumes_from_its_rows(release, tmp_path):
    """A build over rows already written plans nothing again: the index and the card come from the rows."""
    folder, doc = release
    rows = [r for r in doc["assemblies"] if r["family"] == "beams" and r["index"] < 2]
    (tmp_path / ROWS_DIR).mkdir()
    for r in rows:
        (tmp_path / ROWS_DIR / f"{r['id']}.json").write_text(json.dumps(r))
    shutil.copyfile(folder / "workcell.json", tmp_path / "workcell.json")
    out = build(tmp_path, ("beams",), 2, seed=doc["seed"], quiet=True)
    assert out["assemblies"] == rows
    assert "| beams | 2 |" in (tmp_path / CARD_FILE).read_text()
