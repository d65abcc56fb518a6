"""Stability in SAPIEN: a part that falls unless held, a peg that stays in its hole."""

from __future__ import annotations

import numpy as np

from planners.examples import peg_and_block, pieces_m, stacked_boxes
from planners.stability import simulate_held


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
