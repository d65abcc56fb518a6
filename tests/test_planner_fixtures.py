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
