"""Path check on a peg that can only leave upward, and the conservative advancement itself."""

from __future__ import annotations

import numpy as np

from planners.collide import group_manager, pieces_body, removal_length, shrink_convex, sweep_clear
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
