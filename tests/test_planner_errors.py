"""Bad input gets a clear error naming the file and the reason; nothing half-written is left in --out."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from mani_assembly.cad.assemblies._common import Part, Prism, rect
from planners.cli import main
from planners.examples import peg_and_block, write_case
from planners.motion import SafetyLimitError
from planners.part_input import PlanInputError
from planners.parts import load_parts
from planners.pipeline import PlanningError, plan_assembly


def test_unknown_units(tmp_path):
    folder = write_case(tmp_path / "a", peg_and_block())
    with pytest.raises(PlanInputError, match="unknown units 'furlong'"):
        load_parts(folder, "furlong")


def test_non_watertight_and_empty_meshes(tmp_path):
    folder = write_case(tmp_path / "a", peg_and_block())
    box = trimesh.creation.box(extents=[0.01, 0.01, 0.01])
    box.apply_translation([0.1, 0.0, 0.005])  # beside the block
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-2])
    open_box.export(folder / "lid.stl")
    with pytest.raises(
        PlanInputError, match=r"lid\.stl \(part 'lid'\): the mesh is not watertight \(\d+ open edges\); .*--repair"
    ):
        load_parts(folder, "m")
    parts = load_parts(folder, "m", repair=True, clearance=0.0)  # trimesh fills the missing square: one CoACD hull
    assert {p.name for p in parts} == {"block", "peg", "lid"} and parts[1].mesh.is_watertight
    (folder / "lid.stl").unlink()
    (folder / "void.obj").write_text("# nothing\n")
    with pytest.raises(PlanInputError, match=r"void\.obj \(part 'void'\)"):
        load_parts(folder, "m")
    (folder / "void.obj").write_bytes(b"\x00\xff garbage")
    with pytest.raises(PlanInputError, match=r"void\.obj \(part 'void'\)"):
        load_parts(folder, "m")


def test_empty_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(PlanInputError, match=r"empty: the folder has no part meshes"):
        load_parts(tmp_path / "empty", "mm")


def test_units_that_look_wrong_warn():
    from planners.part_input import units_warning

    assert units_warning("base", 0.06, "m") is None
    assert "with --units mm it would be 0.06 m" in units_warning("base", 60.0, "m")
    assert "--units m" in units_warning("base", 0.00006, "mm")
    assert units_warning("base", 5000.0, "m") is None  # no unit makes it plausible: nothing to suggest


def test_poses_file_errors_name_the_file_and_part(tmp_path):
    from planners.part_input import read_poses

    f = tmp_path / "poses.json"
    f.write_text(json.dumps({"a": np.eye(4).tolist(), "b": {"xyz": [1, 2, 3], "quat": [0, 0, 0, 0]}}))
    with pytest.raises(PlanInputError, match=r"poses\.json: part 'b': bad pose \(xyz must be 3 numbers"):
        read_poses(f, ["a", "b"], 1e-3)
    f.write_text(json.dumps({"parts": {"a": np.eye(4).tolist()}}))
    with pytest.raises(PlanInputError, match=r"poses\.json: .*missing for \['b'\]"):
        read_poses(f, ["a", "b"], 1e-3)
    m = np.eye(4)
    m[:3, :3] *= 2
    f.write_text(json.dumps({"a": m.tolist(), "b": np.eye(4).tolist()}))
    with pytest.raises(PlanInputError, match=r"part 'a': bad pose \(the rotation is not orthonormal"):
        read_poses(f, ["a", "b"], 1e-3)
    f.write_text(json.dumps({"a": {"xyz": [10, 0, 0], "quat": [0, 0, 0, 1]}, "b": np.eye(4).tolist()}))
    poses = read_poses(f, ["a", "b"], 1e-3)
    assert np.allclose(poses["a"][:3, 3], [0.01, 0, 0]) and np.allclose(poses["a"][:3, :3], np.diag([-1, -1, 1]))


def test_overlapping_parts_name_the_pair_and_depth(tmp_path):
    a = Part("a", (Prism(rect(0, 0, 20, 20), "z", 0.0, 10.0),), (1, 0, 0))
    b = Part("b", (Prism(rect(0, 0, 20, 20), "z", 8.0, 18.0),), (0, 1, 0))  # 2 mm into a
    folder = write_case(tmp_path / "ov", [a, b])
    with pytest.raises(PlanInputError, match=r"'a' \(a\.obj\) and 'b' \(b\.obj\) overlap .* 2\.000 mm deep"):
        load_parts(folder, "m")


def test_infeasible_assembly_reports_deepest_node_and_check(tmp_path):
    # a part locked inside a closed box (a 6-sided shell in two halves that interlock) cannot come out: model it as
    # a ring with a captive bar whose ends are wider than the hole (the bar cannot leave in any direction)
    ring = Part("ring", (Prism(rect(0, 0, 60, 60) - rect(0, 0, 20, 20), "z", 0.0, 10.0),), (1, 0, 0))
    bar = Part(
        "bar",
        (
            Prism(rect(0, 0, 19, 19), "z", 0.0, 10.0),
            Prism(rect(0, 0, 30, 30), "z", 10.0, 20.0),
            Prism(rect(0, 0, 30, 30), "z", -10.0, 0.0),
        ),
        (0, 1, 0),
    )
    folder = write_case(tmp_path / "locked", [ring, bar])
    out = tmp_path / "out"
    with pytest.raises(PlanningError, match=r"Deepest node: 0 parts removed .* failed the path check"):
        plan_assembly(folder, out, progress=False, budget=40, time_limit=60)
    assert not out.exists()  # nothing half-written
    assert not any(p.name.startswith(".out.") for p in tmp_path.iterdir())


def test_the_time_limit_error_names_the_limit(tmp_path):
    """``time_limit`` counts the parts and the search together (a deadline from the start of planning): loading the
    parts alone takes more than 1 ms, so the search stops at once, with an error that names the 1 ms."""
    folder = write_case(tmp_path / "a", peg_and_block())
    out = tmp_path / "out"
    with pytest.raises(
        SafetyLimitError,
        match=r"the sequence search ran past its 0\.001 CPU s \(a safety net; --time-limit\) after 0 of 40 evaluations",
    ):
        plan_assembly(folder, out, progress=False, budget=40, time_limit=0.001, reference=False)
    assert not out.exists()


def test_cli_exits_nonzero_with_the_reason(tmp_path, capsys):
    folder = write_case(tmp_path / "a", peg_and_block())
    assert main([str(folder), "--units", "parsec", "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "unknown units 'parsec'" in capsys.readouterr().out
    assert not (tmp_path / "o").exists()
    np.testing.assert_(True)
