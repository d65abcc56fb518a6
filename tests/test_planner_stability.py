"""Stability in SAPIEN: a part that falls unless held, a peg that stays in its hole."""

from __future__ import annotations

import numpy as np

from planners.examples import peg_and_block, pieces_m, stacked_boxes
from planners.stability import MAX_MATE_DRIFT_M, mate_drift, simulate_held


def test_part_falls_without_being_held():
    bottom, top = (pieces_m(p) for p in stacked_boxes())
    resting = simulate_held({"bottom": bottom, "top": top}, held="bottom")
    assert resting.stable and resting.displacement_m["top"] < 1e-3
    hanging = simulate_held({"bottom": bottom, "top": top}, held="top")
    assert not hanging.stable and hanging.worst == "bottom"
    assert hanging.displacement_m["bottom"] > 0.1  # it fell, it did not settle


def test_peg_stays_in_hole_but_block_drops_off_a_held_peg():
    block, peg = (pieces_m(p) for p in peg_and_block())
    assert simulate_held({"block": block, "peg": peg}, held="block").stable
    assert not simulate_held({"block": block, "peg": peg}, held="peg").stable


def test_upside_down_flips_the_answer():
    flip = np.diag([1.0, -1.0, -1.0])
    bottom, top = ([q @ flip for q in pieces_m(p)] for p in stacked_boxes())
    assert not simulate_held({"bottom": bottom, "top": top}, held="bottom").stable
    assert simulate_held({"bottom": bottom, "top": top}, held="top").stable


def _box(lo, hi) -> np.ndarray:
    """The 8 corners (m) of the box from ``lo`` to ``hi`` (mm)."""
    lo, hi = np.asarray(lo, float) * 1e-3, np.asarray(hi, float) * 1e-3
    return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def _rod_in_bore(gap_mm: float) -> dict[str, list[np.ndarray]]:
    """A block (x 0..20 mm) with a square through bore along x, 8 mm + 2 ``gap_mm`` wide, and a 120 mm rod in it
    (8 mm square) that sticks out 100 mm: nothing but the bore holds the rod."""
    a = 4.0 + gap_mm
    block = [
        _box((0, -20, a), (20, 20, 20)),
        _box((0, -20, -20), (20, 20, -a)),
        _box((0, -20, -a), (20, -a, a)),
        _box((0, a, -a), (20, 20, a)),
    ]
    return {"block": block, "rod": [_box((1, -4, -4), (120, 4, 4))]}


def test_a_rod_in_a_loose_bore_drifts_where_the_next_part_goes_on():
    """The exported stool's failure (issue 26): the stretcher, hanging in one leg's bore with the default 0.5 mm
    clearance, stays put (settles, then stops) but drifts millimetres at the far end where the next leg goes on."""
    cap = [_box((110, -10, -10), (130, 10, 10))]  # the next part, going on the rod's far end along -x
    drift = {}
    for gap in (0.5, 0.02):
        pieces = _rod_in_bore(gap)
        res = simulate_held(pieces, held="block")
        assert res.stable
        drift[gap], who = mate_drift(pieces, cap, (-1.0, 0.0, 0.0), res.settled)
        assert who == "rod"
    assert drift[0.5] > MAX_MATE_DRIFT_M > 4 * drift[0.02], drift
    # a part that meets nothing that settles: no drift
    assert mate_drift(_rod_in_bore(0.5), [_box((200, -5, -5), (210, 5, 5))], (-1, 0, 0), res.settled) == (0.0, None)
