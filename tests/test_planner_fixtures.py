"""Fixtures: pocket depth puts the centre of mass at the opening, the part is stable (drop) and lifts straight out."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from planners.fixtures import FixtureError, build_fixture, layout
from planners.grasps import Grasp


def _top_grasp(height: float, tcp_z: float) -> Grasp:
    """A grasp from above (TCP z down) across y, at height ``tcp_z`` of a box standing on z = 0."""
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])
    pose[:3, 3] = [0, 0, tcp_z]
    return Grasp(pose, 0.03, np.array([[0, -0.015, tcp_z], [0, 0.015, tcp_z]]))


def test_box_fixture_depth_drop_and_lift():
    box = trimesh.creation.box(extents=[0.02, 0.03, 0.08])
    box.apply_translation([0, 0, 0.04])
    f = build_fixture("box", box, [np.asarray(box.vertices)], _top_grasp(0.08, 0.065))
    assert abs(f.depth - 0.04) < 1e-9  # the centre of mass (4 cm up) sits at the opening
    assert f.lift_clear and f.drop_settle_m < 1e-3
    assert f.mesh.is_watertight


def test_grasp_too_low_has_no_fixture():
    box = trimesh.creation.box(extents=[0.02, 0.03, 0.08])
    box.apply_translation([0, 0, 0.04])
    with pytest.raises(FixtureError, match="too close to the part's bottom"):
        build_fixture("box", box, [np.asarray(box.vertices)], _top_grasp(0.08, 0.01))


def test_layout_fits_or_says_which_does_not():
    box = trimesh.creation.box(extents=[0.02, 0.03, 0.08])
    box.apply_translation([0, 0, 0.04])
    f = build_fixture("box", box, [np.asarray(box.vertices)], _top_grasp(0.08, 0.065))
    origins = layout([f, f, f], np.array([0.4, 0.0, 0.0]), np.array([0.2, 0.2]), gap=0.01)
    xy = np.array([o[:2, 3] for o in origins])
    assert len({tuple(np.round(p, 6)) for p in xy}) == 3
    with pytest.raises(FixtureError, match="do not fit"):
        layout([f] * 40, np.array([0.4, 0.0, 0.0]), np.array([0.1, 0.1]))


def test_a_slab_gripped_at_45_degrees_slides_off_a_flat_floor_and_stays_on_a_stepped_one():
    """The zero-clearance gamepad's top shell (a 120 x 60 x 10 mm slab) could only be gripped at 45 degrees (across
    its width, from above an end); turned so, it stands on an edge, slid along the flat floor under its own overhang
    and tipped 23-26 degrees (35-52 mm) in every pocket, whatever its collision pieces. On a floor stepped up under it
    it settles by under the limit and still lifts straight out."""
    from planners.fixtures import MAX_DROP_SETTLE_M

    slab = trimesh.creation.box(extents=[0.12, 0.06, 0.01])
    s = np.sqrt(0.5)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([[-s, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, -s]])  # approach down and along +x
    pose[:3, 3] = [0.0, 0.0, 0.005]
    grasp = Grasp(pose, 0.06, np.array([[0.0, -0.03, 0.005], [0.0, 0.03, 0.005]]))
    pieces = [np.asarray(slab.vertices)]
    with pytest.raises(FixtureError, match="drop test"):
        build_fixture("slab", slab, pieces, grasp)
    f = build_fixture("slab", slab, pieces, grasp, stepped=True)
    assert f.drop_settle_m < MAX_DROP_SETTLE_M and f.lift_clear and f.mesh.is_watertight
    steps = [p for p in f.pieces if p[:, 2].min() > 0.004 and p[:, 2].max() < f.size[2] - 1e-6]
    assert steps  # risers inside the pocket, under the slab
