"""Exact convex pieces for a user's concave CAD with touching faces: plane splits, clearance where parts meet, gate.

The CAD is :func:`planners.examples.slider_assembly` (manifold3d booleans, mm, touching faces: a base with a channel
and two blind holes, two pins, a slider with two through holes over the pins), exported as a CAD tool does
(part-local float32 STLs in a random frame, poses.json), so that faces are coplanar only to rounding.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from manifold3d import Manifold

from mani_assembly.geometry import check_pieces, pieces_to_manifold
from mani_assembly.geometry.errors import GeometryError
from mani_assembly.geometry.exact import ExactDecompositionError, exact_pieces
from mani_assembly.geometry.verify import piece_width
from planners.examples import export_slider, slider_assembly
from planners.part_input import PlanInputError
from planners.parts import load_parts, neighbours

CLEARANCE_M = 0.0005


def _mesh_m(solid: Manifold) -> trimesh.Trimesh:
    m = solid.scale([1e-3] * 3).to_mesh64()
    return trimesh.Trimesh(np.asarray(m.vert_properties)[:, :3], np.asarray(m.tri_verts, dtype=np.int64))


@pytest.mark.parametrize("name", ["base", "slider"])
def test_plane_splits_are_convex_and_fill_the_solid(name):
    mesh = _mesh_m(slider_assembly()[name])
    pieces, report = exact_pieces(mesh.vertices, mesh.faces, name)
    assert report.reflex_edges > 0 and 2 <= report.pieces <= 80
    assert min(piece_width(p) for p in pieces) >= 1e-5
    assert report.hull_depth < 1e-9  # m: the hull of each piece adds nothing to it
    # the union of the hulls is the solid itself, not just as big: nothing of it lies outside the solid
    union = pieces_to_manifold(pieces)
    solid = slider_assembly()[name].scale([1e-3] * 3)
    assert abs(union.volume() - mesh.volume) / mesh.volume < 1e-6
    assert (union - solid).volume() < 1e-9 * mesh.volume


def test_an_l_shape_is_two_pieces():
    solid = Manifold.cube([40, 10, 10]) + Manifold.cube([10, 10, 40])
    mesh = _mesh_m(solid)
    pieces, report = exact_pieces(mesh.vertices, mesh.faces, "L")
    assert (report.reflex_edges, report.pieces) == (1, 2)
    check_pieces("L", pieces, float(mesh.volume), volume_tolerance=1e-9)


def test_organic_meshes_are_refused_above_the_piece_bound():
    torus = trimesh.creation.torus(major_radius=0.03, minor_radius=0.01, major_sections=32, minor_sections=16)
    with pytest.raises(ExactDecompositionError, match="more than 64 exact convex pieces"):
        exact_pieces(torus.vertices, torus.faces, "torus", max_pieces=64)


@pytest.fixture(scope="module")
def slider_parts(tmp_path_factory):
    folder = export_slider(tmp_path_factory.mktemp("slider_cad"), seed=1)
    report: list = []
    parts = load_parts(folder, "mm", clearance=CLEARANCE_M, report=report)
    return parts, report


def test_every_part_gets_exact_pieces_that_keep_the_clearance(slider_parts):
    import fcl

    from mani_assembly.geometry.clearance import worst_gap
    from mani_assembly.geometry.mesh_bvh import bvh_model

    parts, report = slider_parts
    assert [p.pieces_source for p in parts] == ["exact+clearance 0.5 mm"] * 4
    assert {g.method for g in report} == {"exact"}
    counts = {p.name: len(p.pieces) for p in parts}
    assert counts["pin_left"] == counts["pin_right"] == 1 and counts["base"] <= 80 and counts["slider"] <= 80
    for part in parts:
        near = neighbours(part, parts, CLEARANCE_M)
        assert near, part.name  # every part touches another
        others = {o.name: fcl.CollisionObject(bvh_model(*o.welded())) for o in near}
        gap = worst_gap(part.pieces, others)
        # half the clearance to every other part's exact mesh (two parts treated alike keep all of it)
        assert gap.distance >= 0.5 * CLEARANCE_M / 2 * 0.999, (part.name, gap)
        volume, area = float(part.mesh.volume), float(part.mesh.area)
        check_pieces(part.name, part.pieces, volume, 0.02, lowest_volume=volume - 0.5 * CLEARANCE_M * area)


def test_clearance_is_made_where_the_parts_meet_only(slider_parts):
    parts, _ = slider_parts
    by = {p.name: p for p in parts}
    slider = np.concatenate(by["slider"].pieces)
    pin = np.concatenate(by["pin_left"].pieces)
    top = by["slider"].mesh.bounds[1, 2]
    # the slider's top is free: it stays; its bottom rests on the channel floor: it moves up by half the clearance
    assert slider[:, 2].max() == pytest.approx(top, abs=1e-7)
    assert slider[:, 2].min() == pytest.approx(by["slider"].mesh.bounds[0, 2] + CLEARANCE_M / 2, abs=1e-7)
    # the pin's top stands free above the slider; its foot stands on the blind hole's floor
    assert pin[:, 2].max() == pytest.approx(by["pin_left"].mesh.bounds[1, 2], abs=1e-7)
    assert pin[:, 2].min() == pytest.approx(by["pin_left"].mesh.bounds[0, 2] + CLEARANCE_M / 2, abs=1e-7)


def test_a_part_too_thin_for_the_clearance_names_the_neighbour_the_place_and_the_option(tmp_path):
    from planners.examples import write_part_local

    below = Manifold.cube([40, 40, 10])
    shim = Manifold.cube([40, 40, 0.3]).translate([0, 0, 10])  # 0.3 mm thick between two blocks, touching both
    above = Manifold.cube([40, 40, 10]).translate([0, 0, 10.3])
    folder = write_part_local(tmp_path / "shim", {"below": below, "shim": shim, "above": above}, seed=2)
    with pytest.raises(PlanInputError) as err:
        load_parts(folder, "mm", clearance=CLEARANCE_M)
    message = str(err.value)
    assert "part 'shim'" in message and "--clearance" in message and " mm in the assembled pose" in message
    assert "'above'" in message or "'below'" in message


def test_an_open_mesh_is_refused_by_name():
    with pytest.raises(GeometryError, match="flat: the mesh is not a closed solid"):
        exact_pieces(np.eye(3), np.array([[0, 1, 2]]), "flat")


def test_a_5k_face_part_with_rounded_edges_and_a_bore_is_exact():
    corners = [(x, y, z) for x in (-28, 28) for y in (-18, 18) for z in (2, 18)]
    rounded = Manifold.batch_hull([Manifold.sphere(2, 96).translate(c) for c in corners])  # 2 mm fillets
    mesh = _mesh_m(rounded - Manifold.cylinder(40, 5, 5, 64).translate([0, 0, -10]))
    assert len(mesh.faces) > 5000
    pieces, report = exact_pieces(mesh.vertices, mesh.faces, "rounded")
    assert report.reflex_edges == 64 and report.pieces <= 70  # the fillets are convex: only the bore costs pieces
    check_pieces("rounded", pieces, float(mesh.volume), volume_tolerance=1e-6)


def test_a_finely_tessellated_export_still_gets_exact_pieces(tmp_path):
    """128-segment bores in float32 STLs: the cuts along neighbouring facets (2.8 deg apart) leave slivers, which
    are dropped; every part still gets exact pieces that keep the clearance."""
    import fcl

    from mani_assembly.geometry.clearance import worst_gap
    from mani_assembly.geometry.mesh_bvh import bvh_model

    report: list = []
    folder = export_slider(tmp_path / "fine", seed=3, segments=128)
    parts = load_parts(folder, "mm", report=report, coacd_seconds=1.0)  # CoACD, if it came to that, stops soon
    assert [g.method for g in report] == ["exact"] * 4
    assert max(len(p.pieces) for p in parts) <= 80
    for part in parts:
        others = {o.name: fcl.CollisionObject(bvh_model(*o.welded())) for o in neighbours(part, parts, CLEARANCE_M)}
        assert worst_gap(part.pieces, others).distance >= 0.8 * CLEARANCE_M / 2, part.name


def test_at_zero_clearance_the_pieces_are_the_solids_and_may_touch(tmp_path):
    report: list = []
    parts = load_parts(export_slider(tmp_path / "cad", seed=1), "mm", clearance=0.0, report=report)
    assert [p.pieces_source for p in parts] == ["exact"] * 4
    assert all(g.min_gap > 0 for g in report)  # shrunk by the touching tolerance, nothing meets a neighbour
    for p in parts:
        assert abs(pieces_to_manifold(p.pieces).volume() - p.mesh.volume) / p.mesh.volume < 1e-4, p.name


def test_the_zero_clearance_gamepad_gets_exact_pieces_for_every_part(tmp_path):
    """Two geometry fixes found planning the project's assemblies exported with touching faces: Qhull failed on a
    button flange's halfspaces far from the origin (the flange, 35 % of the button, was dropped), and a top-shell
    wedge at a stick's bore was cut by the plane of the stick's end rather than its side (90 % of it cut away)."""
    from planners.examples import export_zero_clearance

    report: list = []
    parts = load_parts(export_zero_clearance("gamepad", tmp_path / "cad", seed=1), "mm", report=report)
    assert [g.method for g in report] == ["exact"] * 6
    for p in parts:
        lowest = p.mesh.volume - 0.5 * CLEARANCE_M * p.mesh.area
        assert lowest * 0.98 <= pieces_to_manifold(p.pieces).volume() <= p.mesh.volume, p.name


@pytest.mark.slow
def test_the_rounded_assembly_gets_exact_pieces_that_pass_the_plan_check_volume(tmp_path):
    """:func:`planners.examples.rounded_assembly` (5.7k-face parts, 2 mm rounded edges, blind and through holes,
    touching faces): every part gets exact pieces, and their union, as written to collision.json (rounded to 10 nm),
    fills the part. manifold3d's own hull of one of the cover's pieces (1,053 points) was not convex, 2.2 x its
    volume, and ``plan check`` failed the plan; the union is now of Qhull's hulls."""
    from mani_assembly.geometry import load_pieces, save_pieces
    from planners.examples import export_rounded

    report: list = []
    parts = load_parts(export_rounded(tmp_path / "cad", seed=1), "mm", report=report)
    assert [g.method for g in report] == ["exact"] * 4 and min(len(p.mesh.faces) for p in parts[:2]) > 5000
    save_pieces(tmp_path / "collision.json", {p.name: p.pieces for p in parts}, {})
    groups, _ = load_pieces(tmp_path / "collision.json")
    for p in parts:
        lowest = p.mesh.volume - 0.5 * CLEARANCE_M * p.mesh.area
        check_pieces(p.name, groups[p.name], p.mesh.volume, volume_tolerance=0.01, lowest_volume=lowest)
