"""The six benchmark assemblies: shipped assets pass the gate, and a rebuild is byte-identical (against the lock)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from _lock import assert_rebuild_matches

from mani_assembly.cad import DEFAULT_CLEARANCE_M
from mani_assembly.cad.assemblies import ASSEMBLY_NAMES, build_assembly_assets, get_assembly
from mani_assembly.geometry import check_clearance, check_pieces, load_pieces
from mani_assembly.paths import assets_dir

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
    rel_paths = ["collision.json", "manifest.json", *(f"parts/{p.name}.obj" for p in get_assembly("beams").parts)]
    assert_rebuild_matches(assets_dir() / "beams", tmp_path / "beams", rel_paths)
