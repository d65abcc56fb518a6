"""RRT-connect (OMPL) in joint space around an obstacle, collision checked with FCL on FK-posed links."""

from __future__ import annotations

import fcl
import numpy as np

from mani_assembly.geometry.collide import Body, collides, distance, farther_than, translation
from planners.motion import densify, rrt_connect, seed_ompl
from planners.workcell import load_workcell


def test_rrt_connect_goes_around_a_wall():
    seed_ompl(0)
    wc = load_workcell()
    arm = wc.arms["inserter"]
    wall = Body([fcl.Box(0.04, 0.5, 0.25)]).set_pose(translation([0.45, -0.32, 0.30]))
    table = wc.table_body()

    def valid(q):
        arm.set_config(q)
        return not collides(arm.manager, wall.manager) and not collides(arm.manager, table.manager)

    start = wc.home_q.copy()
    start[0] = -0.9
    goal = wc.home_q.copy()
    goal[0] = 0.9
    assert valid(start) and valid(goal)
    straight = densify([start, goal], 0.02)
    assert not all(valid(q) for q in straight)  # the direct swing hits the wall
    path = rrt_connect(arm, start, goal, valid, np.random.default_rng(0), max_checks=20_000)
    assert path is not None
    assert np.allclose(path[0], start) and np.allclose(path[-1], goal)
    assert all(valid(q) for q in densify(path, 0.02))


def test_farther_than_agrees_with_the_distance_it_skips():
    """The transit clearance's test: an arm against the other arm at random joints, at limits around the distance."""
    wc = load_workcell()
    arm, other = wc.arms["inserter"], wc.arms["holder"]
    rng = np.random.default_rng(3)
    answers = set()
    for _ in range(60):
        arm.set_config(rng.uniform(arm.lower, arm.upper))
        other.set_config(rng.uniform(other.lower, other.upper))
        d = distance(arm.manager, other.manager)
        if d <= 0:  # overlapping: the limits below are all positive
            assert not farther_than(arm.manager, other.manager, 0.01)
            continue
        for limit in (max(d - 0.005, 1e-4), d + 0.005, 0.01, 0.05, 0.3):
            assert farther_than(arm.manager, other.manager, limit) == (d >= limit), (d, limit)
            answers.add(d >= limit)
    assert answers == {True, False}
