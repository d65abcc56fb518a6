"""The disassembly search on tiny cases with known answers, through the same entry points as real assemblies."""

from __future__ import annotations

import numpy as np

from planners.examples import peg_and_block, write_case
from planners.motion import CpuDeadline
from planners.parts import load_parts
from planners.problem import AssemblyProblem
from planners.sequence import search_sequence
from planners.workcell import load_workcell


def test_peg_goes_in_top_down_into_the_held_block(tmp_path):
    parts = load_parts(write_case(tmp_path / "peg", peg_and_block()), "m")
    pb = AssemblyProblem(parts, load_workcell(), np.eye(3), seed=0)
    steps = search_sequence(pb, budget=50, deadline=CpuDeadline.after(60))
    assert steps is not None and len(steps) == 1
    (step,) = steps
    assert step.part == "peg" and step.held == "block"
    assert np.allclose(step.direction, [0, 0, -1])  # inserted straight down
    assert pb.stats.evaluations >= 1 and pb.stats.dual_arm_checks >= 1
    # both arms really reach: FK of the last insertion configuration is the planned inserted TCP pose
    assert np.abs(pb.inserter.fk(step.q_insert[-1]) - step.grasp_m_pose).max() < 1e-4
    assert np.abs(pb.holder.fk(step.q_hold) - step.grasp_h_pose).max() < 1e-4
    # the inserting gripper's contacts stay off the block (it does not hold the section that goes in)
    contacts = step.grasp_m.contacts @ pb.T[:3, :3].T + pb.T[:3, 3]
    block_top = pb.world_verts["block"][:, 2].max()
    assert contacts[:, 2].min() > block_top + 0.002


def test_upside_down_is_found_when_upright_is_unstable(tmp_path):
    """Upside down (the peg's head on the table side), only holding the peg keeps the block; the planner's
    orientation loop must then still produce a stable, feasible order."""
    from planners.examples import stacked_boxes

    parts = load_parts(write_case(tmp_path / "boxes", stacked_boxes()), "m")
    flipped = AssemblyProblem(parts, load_workcell(), np.diag([1.0, -1.0, -1.0]), seed=0)
    steps = search_sequence(flipped, budget=50, deadline=CpuDeadline.after(60))
    assert steps is not None
    # flipped, "top" is below: it must be the held first part and "bottom" goes on it from above
    assert steps[0].part == "bottom" and steps[0].held == "top"
    assert np.allclose(steps[0].direction, [0, 0, -1])
