"""Geometry of one insertion joint: the held part's reference frame at its leading feature, and how deep it engages.

Pure functions on convex pieces ``(N, 3)`` in one frame (metres) and a unit insertion direction.
"""

from __future__ import annotations

import fcl
import numpy as np

from mani_assembly.geometry.collide import object_collides
from mani_assembly.geometry.verify import _fcl_convex

LEADING_BAND_M = 0.001  # vertices this close to the most advanced point along the direction form the leading feature


def frame_with_z(z_axis: np.ndarray) -> np.ndarray:
    """A rotation whose z axis is ``z_axis`` (x from a fixed helper axis): deterministic for a given direction."""
    z = np.asarray(z_axis, dtype=np.float64)
    z = z / np.linalg.norm(z)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def leading_feature_frame(vertices: np.ndarray, direction: np.ndarray, band: float = LEADING_BAND_M) -> np.ndarray:
    """The joint frame (4x4) of a part moving along ``direction``: z against the motion, origin at its leading feature.

    The leading feature is the set of vertices within ``band`` of the part's most advanced point along ``direction``
    (a peg's tip face; the tips of all pegs of a multi-peg part); the origin is the centre of their bounding box
    across the direction, on the most advanced plane. Rotation actions then turn the part about the point where it
    meets the joint, as they turn an FMB peg about its tip.
    """
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    rot = frame_with_z(-d)
    local = np.asarray(vertices, dtype=np.float64) @ rot  # coordinates in the frame's axes
    lead = local[:, 2].min()  # most advanced along d = lowest along z = -d
    front = local[local[:, 2] <= lead + band]
    centre = 0.5 * (front[:, :2].min(axis=0) + front[:, :2].max(axis=0))
    frame = np.eye(4)
    frame[:3, :3] = rot
    frame[:3, 3] = rot @ np.array([centre[0], centre[1], lead])
    return frame


def engaged_length(
    moving: list[np.ndarray],
    fixed: list[np.ndarray],
    direction: np.ndarray,
    max_length: float,
    gap: float = 0.001,
    tol: float = 2.5e-4,
) -> float:
    """How far (m) the part travels inside its joint: backing out along ``-direction`` from the inserted pose, the
    distance from the goal at which the part's pieces first stand ``gap`` clear of every fixed piece.

    Bisection on the backing-out distance in ``[0, max_length]`` to ``tol``, with FCL distances between convex pieces.
    A part already ``gap`` clear when inserted (it touches nothing) engages 0 m.
    """
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    lo_box = np.min([p.min(axis=0) for p in moving], axis=0) - np.abs(d) * max_length - gap
    hi_box = np.max([p.max(axis=0) for p in moving], axis=0) + np.abs(d) * max_length + gap
    near = [p for p in fixed if np.all(p.max(axis=0) >= lo_box) and np.all(p.min(axis=0) <= hi_box)]
    if not near:
        return 0.0

    moving_objs = [_fcl_convex(p) for p in moving]  # hulls built once; the moving ones are translated
    fixed_objs = [_fcl_convex(p) for p in near]
    request = fcl.DistanceRequest(enable_nearest_points=False, gjk_solver_type=fcl.GJKSolverType.GST_INDEP)

    def clear(s: float) -> bool:
        shift = fcl.Transform(-d * s)
        for obj in moving_objs:
            obj.setTransform(shift)
            for other in fixed_objs:
                if fcl.distance(obj, other, request, fcl.DistanceResult()) < gap:
                    return False
        return True

    return bisect_extent(lambda s: not clear(s), max_length, tol)[1]


def bisect_extent(holds, high: float, tol: float) -> tuple[float, float]:
    """Where a property that holds from 0 stops holding on ``[0, high]``, by bisection: ``(lo, hi)`` with ``holds(lo)``,
    not ``holds(hi)`` and ``hi - lo <= tol``; ``(0, 0)`` if it does not hold at 0, ``(high, high)`` if it holds at
    ``high``."""
    if not holds(0.0):
        return 0.0, 0.0
    if holds(high):
        return float(high), float(high)
    lo, hi = 0.0, float(high)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if holds(mid) else (lo, mid)
    return lo, hi


def convex_manager(pieces: list[np.ndarray]) -> fcl.DynamicAABBTreeCollisionManager:
    """A broad-phase FCL manager of convex pieces (built once, queried many times)."""
    manager = fcl.DynamicAABBTreeCollisionManager()
    manager.registerObjects([_fcl_convex(p) for p in pieces])
    manager.setup()
    return manager


def pieces_collide(objects: list[fcl.CollisionObject], transform: np.ndarray, manager) -> bool:
    """Whether any of ``objects`` (convex, own frame), posed by the 4x4 ``transform``, overlaps the manager's."""
    tf = fcl.Transform(transform[:3, :3], transform[:3, 3])
    for obj in objects:
        obj.setTransform(tf)
        if object_collides(obj, manager):
            return True
    return False
