"""Antipodal grasps (friction cone, widths) and the gripper collision test."""

from __future__ import annotations

import numpy as np
import trimesh

from mani_assembly.geometry.collide import collides, pieces_body
from planners.grasps import MAX_WIDTH_M, antipodal_candidates, collision_free_grasps, gripper_body


def _box(extents):
    box = trimesh.creation.box(extents=extents)
    return box, [np.asarray(box.vertices)]


def test_antipodal_widths_are_box_sides_within_the_gripper():
    box, pieces = _box([0.03, 0.05, 0.09])
    grasps = antipodal_candidates(box, np.random.default_rng(0), n_points=300)
    widths = {round(g.width, 6) for g in grasps}
    assert widths <= {0.03, 0.05}  # 0.09 is wider than the gripper opens
    assert all(g.width <= MAX_WIDTH_M for g in grasps)
    for g in grasps[:50]:  # closing axis along a face normal, TCP frame orthonormal
        r = g.pose[:3, :3]
        assert np.allclose(r.T @ r, np.eye(3), atol=1e-9)
        assert np.isclose(np.abs(r[:, 1]).max(), 1.0)


def test_friction_cone_rejects_slanted_faces():
    wedge = trimesh.Trimesh(
        vertices=[[0, 0, 0], [0.04, 0, 0], [0, 0.04, 0], [0, 0, 0.01], [0.04, 0, 0.01], [0, 0.04, 0.01]],
        faces=[[0, 2, 1], [3, 4, 5], [0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [2, 0, 3], [2, 3, 5]],
    )
    assert wedge.is_watertight
    axes = [g.pose[:3, 1] for g in antipodal_candidates(wedge, np.random.default_rng(0), n_points=400)]
    # only top/bottom pairs (z) are antipodal; a hypotenuse face against a leg is 45 deg off (cone is 26.6 deg)
    assert axes and all(abs(a[2]) > 0.99 for a in axes)


def test_a_grasp_that_collides():
    box, pieces = _box([0.03, 0.05, 0.04])
    own = pieces_body(pieces)
    tcp_inside = np.eye(4)  # the TCP in the box's centre: the fingers sit inside the part
    assert collides(gripper_body(tcp_inside, 0.005).manager, own.manager)
    kept = collision_free_grasps(box, own, np.random.default_rng(0), n_keep=16)
    assert kept and not any(collides(gripper_body(g.pose, g.finger_opening()).manager, own.manager) for g in kept)
