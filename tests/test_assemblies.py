"""The six benchmark assemblies: shipped assets pass the gate, and a rebuild is byte-identical (against the lock)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from _lock import assert_rebuild_matches

from mani_assembly.cad import DEFAULT_CLEARANCE_M
from mani_assembly.cad.assemblies import ASSEMBLY_NAMES, build_assembly_assets, get_assembly, lead_in_collision_name
from mani_assembly.cad.assemblies._common import LeadIn, Prism, bore, disk, joint_lead_ins, rect
from mani_assembly.geometry import (
    GeometryError,
    check_clearance,
    check_pieces,
    load_pieces,
    min_distance,
    pieces_to_manifold,
)
from mani_assembly.paths import assets_dir, tasks_dir
from mani_assembly.plans import load_plan

PART_COUNTS = {"beams": 5, "stool": 5, "plumber_block": 5, "gamepad": 6, "toy_car": 6, "drone": 9}


@pytest.mark.parametrize("name", ASSEMBLY_NAMES)
def test_shipped_assets_pass_the_gate(name):
    root = assets_dir() / name
    manifest = json.loads((root / "manifest.json").read_text())
    groups, meta = load_pieces(root / "collision.json")
    assert len(manifest["parts"]) == PART_COUNTS[name] == len(groups)
    assert meta["clearance_m"] == DEFAULT_CLEARANCE_M
    spec = get_assembly(name)
    for part in manifest["parts"]:
        mesh = trimesh.load(root / part["mesh"], force="mesh", process=False)
        assert mesh.is_watertight, part["name"]
        extent = np.ptp(mesh.vertices, axis=0)
        assert extent.max() < 0.3, f"{part['name']} is {extent} m: metres, not millimetres"
        check_pieces(part["name"], groups[part["name"]], float(mesh.volume))
    by_name = {p.name: p for p in spec.parts}
    for joint in spec.joints:  # every joint keeps its clearance (exact pieces, FCL)
        section = [q * 1e-3 for k in joint.section for q in by_name[joint.part].prisms[k].pieces()]
        check_clearance(f"{name}:{joint.part}", section, groups[joint.other], DEFAULT_CLEARANCE_M)
    assert (root / "preview.png").stat().st_size > 1000


def test_character_of_the_set():
    directions = set()
    for name in ASSEMBLY_NAMES:
        for part in get_assembly(name).parts:
            directions |= {p.axis for p in part.prisms}
    assert {"x", "y", "z"} <= directions  # side (x, y) and top-down (z) joints exist
    gamepad = get_assembly("gamepad")
    pegs = [j for j in gamepad.joints if j.part == "bottom_shell" and j.other == "top_shell"]
    assert len(pegs) == 4  # one step aligns the shells through four differently shaped pegs


def test_rebuild_is_byte_identical(tmp_path):
    summary = build_assembly_assets("beams", tmp_path)
    assert summary["parts"] == 5 and summary["min_joint_gap_m"] >= 0.8 * DEFAULT_CLEARANCE_M
    rel_paths = [
        "collision.json",
        lead_in_collision_name(2.0),
        "manifest.json",
        *(f"parts/{p.name}.obj" for p in get_assembly("beams").parts),
    ]
    assert_rebuild_matches(assets_dir() / "beams", tmp_path / "beams", rel_paths)


@pytest.mark.parametrize("name", ASSEMBLY_NAMES)
def test_shipped_lead_ins_pass_the_gate_and_keep_every_joint_clear(name):
    root = assets_dir() / name
    lead_in = json.loads((root / "manifest.json").read_text())["lead_in"]
    groups, meta = load_pieces(root / lead_in["collision"])
    sharp, _ = load_pieces(root / "collision.json")
    assert meta["lead_in_chamfer_m"] == lead_in["chamfer_m"] == 0.002 and set(groups) == set(sharp)
    spec = get_assembly(name)
    leads = joint_lead_ins(spec, 2.0)
    for part in spec.parts:
        union = pieces_to_manifold(groups[part.name]).volume()
        sharp_union = pieces_to_manifold(sharp[part.name]).volume()
        if part.name in leads:  # material is only taken away, by the volume the gate measured
            removed = sharp_union - union
            assert removed == pytest.approx(lead_in["gate"]["parts"][part.name]["lead_in_volume_m3"], rel=0.02)
            assert removed > 0
        else:
            assert union == pytest.approx(sharp_union, rel=1e-9)
    by_name = {p.name: p for p in spec.parts}
    for joint in spec.joints:
        section = [q * 1e-3 for k in joint.section for q in by_name[joint.part].prisms[k].pieces()]
        check_clearance(f"{name}:{joint.part}", section, groups[joint.other], DEFAULT_CLEARANCE_M)


@pytest.mark.parametrize("name", ASSEMBLY_NAMES)
def test_every_lead_in_faces_the_part_that_comes_in_as_the_shipped_plan_has_it(name):
    """A joint's ``insert_along`` is the plan's insertion direction, taken into the assembly frame and made relative
    (when the holed part is the one that moves, the peg comes in the other way)."""
    spec, plan = get_assembly(name), load_plan(tasks_dir() / name / "plan.json")
    order = {step.moving: step for step in plan.steps}
    poses = {p.name: np.asarray(p.assembled_pose, dtype=np.float64) for p in plan.parts}
    for joint in spec.joints:
        part_step, other_step = order.get(joint.part), order.get(joint.other)
        later = part_step if other_step is None or (part_step and part_step.index > other_step.index) else other_step
        w, x, y, z = poses[later.moving][3:]
        rot = trimesh.transformations.quaternion_matrix([w, x, y, z])[:3, :3]
        along = rot.T @ np.asarray(later.insertion_direction, dtype=np.float64)
        along = along if later.moving == joint.part else -along
        np.testing.assert_allclose(along, joint.direction, atol=1e-6, err_msg=f"{name}: {joint}")
    assert sum(len(v) for v in joint_lead_ins(spec, 2.0).values()) >= len(spec.joints) // 2


def _block_with_bore(lead_ins=()) -> tuple[Prism, list[LeadIn]]:
    return Prism(rect(0, 0, 20, 20) - bore(0, 0, 4.0), "z", 0.0, 10.0), list(lead_ins)


def test_a_lead_in_catches_a_peg_that_a_sharp_opening_stops():
    """A 4 mm peg 1.5 mm off the bore's axis (3x the clearance), its tip 0.9 mm inside the opening: clear of the
    bevelled block, in the sharp one; the pieces fill exactly the solid that the bevel's air is cut from."""
    block, leads = _block_with_bore([LeadIn(0, 0, "hi", 2.0)])
    pin = Prism(disk(1.5, 0.0, 4.0), "z", 9.1, 30.0).pieces()
    bevelled, sharp = block.pieces(leads), block.pieces()
    assert min_distance(pin, bevelled).distance > 1e-5
    assert min_distance(pin, sharp).distance <= 0.0
    solid = block.manifold(leads)
    assert pieces_to_manifold(bevelled).volume() == pytest.approx(solid.volume(), rel=1e-9)
    assert block.manifold().volume() - solid.volume() > 0


def test_a_lead_in_that_does_not_fit_is_a_clear_error():
    block, _ = _block_with_bore()
    with pytest.raises(GeometryError, match="leaves less than 1.0 mm of material"):
        block.pieces([LeadIn(0, 0, "hi", 5.5)])
    with pytest.raises(GeometryError, match="do not fit a 10.0 mm long prism"):
        block.pieces([LeadIn(0, 0, "hi", 5.0), LeadIn(0, 0, "lo", 5.0)])
    with pytest.raises(GeometryError, match="holes 0..0"):
        block.pieces([LeadIn(0, 3, "hi", 1.0)])
