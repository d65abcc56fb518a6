"""The plan format's one door, ``mani_assembly.plans``: typed reading of the shipped plans, errors that name the file
and the field, a writer that refuses malformed plans, the workcell reader, and the step scenes."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from mani_assembly import plans as pf
from mani_assembly.paths import tasks_dir

NAME = "plumber_block"


@pytest.fixture(scope="module")
def doc() -> dict:
    return json.loads((tasks_dir() / NAME / "plan.json").read_text())


def test_shipped_plan_reads_typed():
    plan = pf.load_plan(NAME)
    assert plan.name == NAME and plan.path == (tasks_dir() / NAME / "plan.json")
    assert plan.sequence[0] == plan.first_part and len(plan.sequence) == len(plan.parts)
    step = plan.steps[1]
    assert step.insertion_path.shape[1] == 7 and step.grasp_moving.shape == (4, 4) and step.q_hold.shape == (7,)
    assert step.insertion_length_m > 0 and step.segments[0].obstacles is not None
    assert plan.part(step.moving).mesh.is_file() and plan.collision.is_file() and plan.fixture_collision.is_file()
    assert np.allclose(plan.assembly_frame[:3, 3], plan.part(step.moving).assembled_pose[:3])
    with pytest.raises(KeyError, match="no part 'nope'"):
        plan.part("nope")


def _broken(doc: dict, edit) -> dict:
    d = copy.deepcopy(doc)
    edit(d)
    return d


@pytest.mark.parametrize(
    "edit, message",
    [
        (
            lambda d: d["steps"][2].update(insertion_path=[[0.0] * 6] * 3),
            r"steps\[2\]\.insertion_path: expected \(N, 7\)",
        ),
        (lambda d: d["steps"][1].pop("held"), r"steps\[1\]\.held: missing"),
        (lambda d: d["steps"][0].update(moving="gear"), r"steps\[0\]\.moving: 'gear' is not one of the parts"),
        (lambda d: d.update(schema_version=7), r"schema_version: 7, expected 1"),
        (lambda d: d.update(units="mm"), r"units: 'mm', expected 'm'"),
        (lambda d: d["parts"][0].update(mass_kg=-1), r"parts\[0\]\.mass_kg: expected a number > 0"),
        (lambda d: d["first_part"]["grasp"].update(tcp_in_part=np.eye(3).tolist()), r"first_part\.grasp\.tcp_in_part"),
        (lambda d: d["steps"][0]["segments"][0].update(kind="teleport"), r"segments\[0\]\.kind: 'teleport'"),
        (lambda d: d["steps"][3].update(assembled=["base"]), r"steps\[3\]\.assembled: \['base'\], expected"),
        (lambda d: d["fixtures"].pop(), r"fixtures: cover"),
        (
            lambda d: d["steps"][1]["grasp_held"].update(q=[0.0, float("nan")] + [0.0] * 5),
            r"grasp_held\.q: expected finite",
        ),
    ],
    ids=[
        "path-shape",
        "missing",
        "unknown-part",
        "version",
        "units",
        "mass",
        "grasp",
        "kind",
        "sequence",
        "fixtures",
        "nan",
    ],
)
def test_malformed_plans_name_file_and_field(doc, tmp_path, edit, message):
    bad = _broken(doc, edit)
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(bad))
    with pytest.raises(pf.PlanFormatError, match=message) as info:
        pf.load_plan(tmp_path)
    assert str(path) in str(info.value)
    assert isinstance(info.value, ValueError)
    with pytest.raises(pf.PlanFormatError, match=message):
        pf.write_plan(tmp_path / "out.json", bad)  # the writer refuses it too
    assert not (tmp_path / "out.json").exists()


def test_writer_round_trips(doc, tmp_path):
    out = pf.write_plan(tmp_path / "plan.json", doc)
    assert out.read_text() == pf.dumps_plan(doc)
    assert pf.load_plan(out).steps[-1].moving == doc["steps"][-1]["moving"]


def test_entries_build_what_the_reader_reads():
    seg = pf.segment_entry("inserter", "insert", [np.zeros(7), np.ones(7)], 0.01, "b", ["a"], [], np.zeros(7), 0.02)
    t = np.eye(4)
    step = pf.step_entry(
        0, "b", "a", ["a"], np.array([0, 0, -1.0]), 0.02, [t, t], t, 0.01, t, 0.02, np.zeros(7), {}, [seg]
    )
    parts = [pf.part_entry(n, f"{n}.obj", 1.0, "collision.json", t, 1e-6, 1200.0) for n in "ab"]
    fixtures = [pf.fixture_entry(n, t, t, 0.01, np.ones(3), 0.0, True) for n in "ab"]
    d = pf.plan_document(
        "toy", 0, "w.json", "parts", "collision.json", "as_modelled", t, parts, "a", t, fixtures, [], [step], {}
    )
    plan = pf.validate_plan(d, "toy/plan.json")
    assert plan.steps[0].segments[0].carrying == "b" and plan.parts[0].mass_kg == pytest.approx(1.2e-3)
    with pytest.raises(pf.PlanFormatError, match="unknown optional fields"):
        pf.plan_document("toy", 0, "w", "p", "c", "o", t, parts, "a", t, fixtures, [], [step], {}, colour="red")


def test_pose_conversions_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        m = pf.pose_to_matrix([*rng.normal(size=3), *q])
        assert np.allclose(pf.pose_to_matrix(pf.matrix_to_pose(m)), m, atol=1e-8)
        assert pf.matrix_to_pose(m)[3] >= 0


def test_workcell_reader(tmp_path):
    wc = pf.load_workcell_spec()
    assert set(wc.arms) == {"inserter", "holder"} and wc.home_q.shape == (7,)
    raw = json.loads((tasks_dir() / "workcell.json").read_text())
    del raw["arms"]["holder"]
    (tmp_path / "w.json").write_text(json.dumps(raw))
    with pytest.raises(pf.PlanFormatError, match=r"w\.json: arms: roles \['holder'\] missing"):
        pf.load_workcell_spec(tmp_path / "w.json")
    raw = json.loads((tasks_dir() / "workcell.json").read_text())
    raw["table"]["size"] = [1, 1]
    (tmp_path / "w.json").write_text(json.dumps(raw))
    with pytest.raises(pf.PlanFormatError, match=r"table\.size: expected \(3,\) numbers, got shape \(2,\)"):
        pf.load_workcell_spec(tmp_path / "w.json")


def test_schema_doc_lists_every_written_field(doc):
    from mani_assembly.paths import repo_dir

    if repo_dir() is None:
        pytest.skip("docs are not installed with the wheel")
    text = (repo_dir() / "docs" / "plan_schema.md").read_text()
    keys = set(doc) | set(doc["parts"][0]) | set(doc["steps"][0]) | set(doc["fixtures"][0])
    keys |= set(doc["steps"][0]["segments"][0]) | set(doc["steps"][0]["segments"][0]["obstacles"])
    missing = sorted(k for k in keys if f"`{k}`" not in text)
    assert not missing, f"docs/plan_schema.md does not document: {missing}"


def test_the_door_is_numpy_only():
    """``import mani_assembly.plans`` loads no simulator, mesh or collision library (the planner, ``plan check`` and
    the leaderboard read plans through it); only ``mani_assembly.plans.steps`` needs FCL."""
    import subprocess
    import sys

    heavy = ("torch", "sapien", "mani_skill", "trimesh", "fcl", "manifold3d")
    code = f"import sys, mani_assembly.plans; print([m for m in {heavy!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "[]"


def test_step_scene_and_the_preset_files():
    from mani_assembly.plans.steps import collision_path, resolve_step_plan, step_scene

    plan = pf.load_plan(NAME)
    assert collision_path(plan) == plan.collision
    assert collision_path(plan, "paper").parent == plan.collision.parent != collision_path(plan, "paper")
    with pytest.raises(ValueError, match="preset 'nope' is not one of: plan, paper"):
        collision_path(plan, "nope")
    scene = step_scene(str(plan.path), 1)
    step = plan.steps[1]
    assert scene.moving == step.moving and scene.assembled == step.assembled
    assert set(scene.fixed_pieces) == set(step.assembled) and scene.part_pieces
    assert scene.goal.shape == (4, 4) and np.allclose(scene.goal[:3, 2], -step.insertion_direction)
    assert 0 < scene.engaged_m <= step.insertion_length_m + 1e-9
    assert resolve_step_plan(NAME, None).path == plan.path
    with pytest.raises(ValueError, match="give exactly one of assembly=<name> or plan=<plan folder>"):
        resolve_step_plan(NAME, plan.path)
    with pytest.raises(ValueError, match="assembly 'nope' is not one of: "):
        resolve_step_plan("nope", None)
