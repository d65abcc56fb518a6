"""Pinocchio IK on mani-skill's Panda: FK round trip, unreachable targets, link collision bodies posed by FK."""

from __future__ import annotations

import numpy as np

from mani_assembly.geometry.collide import collides
from planners.robot import NEUTRAL_Q, PandaArm, seed_list
from planners.workcell import load_workcell, matrix_to_pose, pose_to_matrix


def test_ik_round_trip_and_unreachable():
    arm = PandaArm("a", np.eye(4))
    rng = np.random.default_rng(0)
    target = arm.fk(NEUTRAL_Q)
    target[:3, 3] += [0.1, -0.15, -0.2]
    q = arm.ik(target, seed_list(rng, arm, []))
    assert q is not None and arm.within_limits(q)
    assert np.abs(arm.fk(q) - target).max() < 1e-5
    far = np.eye(4)
    far[:3, 3] = [1.5, 0, 0.3]
    assert arm.ik(far, seed_list(rng, arm, [], n_random=2)) is None


def test_workcell_arms_and_table():
    wc = load_workcell()
    ins, hol = wc.arms["inserter"], wc.arms["holder"]
    table = wc.table_body().manager
    assert not collides(ins.set_config(wc.home_q).manager, table)
    assert not collides(ins.manager, hol.set_config(wc.home_q).manager)
    # the hand driven down through the table top
    low = np.array([0.0, 1.5, 0.0, -1.0, 0.0, 1.0, 0.0])
    assert ins.fk(low)[2, 3] < 0
    assert collides(ins.set_config(low).manager, table)


def test_pose_conversions_round_trip():
    pose = [0.1, -0.2, 0.3, 0.5, 0.5, -0.5, 0.5]
    assert np.allclose(matrix_to_pose(pose_to_matrix(pose)), pose)
