"""Path check on a peg that can only leave upward, and the conservative advancement itself."""

from __future__ import annotations

import numpy as np

from mani_assembly.geometry.collide import group_manager, pieces_body, removal_length, shrink_convex, sweep_clear
from planners.examples import peg_and_block, pieces_m


def _sweep(direction, peg, block):
    d = np.asarray(direction, dtype=float)
    length = removal_length(np.concatenate(peg), block, d) + 0.001
    ok, _, queries = sweep_clear(pieces_body(peg), group_manager([pieces_body(block)]), np.eye(4), d, length, 2e-4)
    return ok, queries


def test_peg_leaves_only_upward():
    block, peg = (pieces_m(p) for p in peg_and_block())
    results = {tuple(d): _sweep(d, peg, block)[0] for d in np.vstack([np.eye(3), -np.eye(3)])}
    assert results[(0.0, 0.0, 1.0)] is True
    assert [d for d, ok in results.items() if ok] == [(0.0, 0.0, 1.0)]


def test_touching_at_start_is_allowed_but_overlap_is_not():
    block, peg = (pieces_m(p) for p in peg_and_block())
    ok, queries = _sweep([0, 0, 1], peg, block)  # the head rests on the block (touching)
    assert ok and queries > 2
    sunk = [p - np.array([0, 0, 0.0005]) for p in peg]  # pushed 0.5 mm into the block
    assert _sweep([0, 0, 1], sunk, block)[0] is False


def test_shrink_moves_faces_inward_exactly():
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    small = shrink_convex(cube, 0.1)
    assert np.allclose(small.min(axis=0), 0.1) and np.allclose(small.max(axis=0), 0.9)


def test_removal_length_ignores_what_is_not_ahead():
    block, peg = (pieces_m(p) for p in peg_and_block())
    far = [p + np.array([1.0, 0, 0]) for p in block]  # off to the side: never in the way of an upward removal
    assert removal_length(np.concatenate(peg), far, np.array([0, 0, 1.0])) == 0.0
    up = removal_length(np.concatenate(peg), block, np.array([0, 0, 1.0]))
    assert abs(up - 0.018) < 1e-9  # the peg's tip (z = 2 mm) must rise past the block's top (20 mm)


def _blind_hole_case(sink_mm: float = 0.0):
    """A 30 mm cube with a 12 mm blind hole 20 mm deep and a peg of exactly the hole's size (zero clearance: the
    same 32-gon, faces coincide) sitting ``sink_mm`` deeper than the hole's floor (manifold3d booleans, metres)."""
    from manifold3d import CrossSection, Manifold

    circle = CrossSection.circle(6.0, 32)
    block = Manifold.cube([30.0, 30.0, 30.0], center=True) - Manifold.extrude(circle, 20.0).translate([0, 0, -5.0])
    peg = Manifold.extrude(circle, 30.0).translate([0, 0, -5.0 - sink_mm])
    out = []
    for solid in (block, peg):
        m = solid.scale([1e-3] * 3).to_mesh()
        out.append((np.asarray(m.vert_properties)[:, :3].astype(np.float64), np.asarray(m.tri_verts)))
    return out


def test_exact_mesh_keeps_a_blind_hole_open_where_a_hull_fills_it():
    from mani_assembly.geometry.collide import mesh_body

    (bv, bf), (pv, pf) = _blind_hole_case()
    block, peg = mesh_body(bv, bf), mesh_body(pv, pf)
    assert 1e-5 < block.tolerance < 1e-4  # 0.05 % of the 52 mm diagonal
    fixed = group_manager([block])
    ok, _, _ = sweep_clear(peg, fixed, np.eye(4), np.array([0, 0, 1.0]), 0.03, 2e-4)
    assert ok  # touching the hole's walls and floor, sliding out: contact, not collision
    sideways, _, _ = sweep_clear(peg, fixed, np.eye(4), np.array([1.0, 0, 0]), 0.03, 2e-4)
    assert not sideways
    hull = pieces_body([bv])  # one convex hull of the block: the hole is filled
    assert not sweep_clear(pieces_body([pv]), group_manager([hull]), np.eye(4), np.array([0, 0, 1.0]), 0.03, 2e-4)[0]


def test_exact_mesh_rejects_penetration_beyond_the_tolerance():
    from mani_assembly.geometry.collide import mesh_body

    (bv, bf), (pv, pf) = _blind_hole_case(sink_mm=0.3)  # the peg 0.3 mm into the hole's floor
    fixed = group_manager([mesh_body(bv, bf)])
    assert not sweep_clear(mesh_body(pv, pf), fixed, np.eye(4), np.array([0, 0, 1.0]), 0.03, 2e-4)[0]
    (bv, bf), (pv, pf) = _blind_hole_case(sink_mm=0.02)  # 20 um: below the two parts' tolerances (~26 + 19 um)
    fixed = group_manager([mesh_body(bv, bf)])
    assert sweep_clear(mesh_body(pv, pf), fixed, np.eye(4), np.array([0, 0, 1.0]), 0.03, 2e-4)[0]


def test_path_checks_implied_by_earlier_ones_give_the_sweeps_answers():
    """The search asks each part's paths against fewer and fewer parts: a path clear of more parts is clear of fewer,
    one blocked by fewer is blocked by more, and those answers, taken without a sweep, are the sweeps' own."""
    from mani_assembly.paths import assets_dir
    from planners.parts import load_parts
    from planners.problem import AssemblyProblem
    from planners.workcell import load_workcell

    parts = load_parts(assets_dir() / "plumber_block" / "parts", "m")
    shared: dict = {}
    implied = AssemblyProblem(parts, load_workcell(), np.eye(3), shared=shared)
    names = frozenset(implied.names)
    directions = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    asked = []
    for part in sorted(names):
        others = sorted(names - {part})
        for rest in (names - {part}, frozenset(others[1:]), frozenset(others[:1]), frozenset()):  # fewer and fewer
            for d in directions:
                asked.append((part, rest, d, implied.path_clear(part, rest, d)))
    swept = AssemblyProblem(parts, load_workcell(), np.eye(3), shared=shared)
    for part, rest, d, answer in asked:
        swept._path_cache.clear()  # every answer from its own sweep
        assert swept.path_clear(part, rest, d) == answer, (part, sorted(rest), d)
    assert swept.stats.path_checks == len(asked)
    assert implied.stats.path_checks <= len(asked) - 10  # measured: 44 of the 60 swept
    assert {ok for *_, (ok, _) in asked} == {True, False}
