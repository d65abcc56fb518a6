"""How far a part travels inside the other parts' holes on its way in, measured on the exact solids.

A part is *inside a hole* at a point of its insertion path when the fixed parts hold it on both sides across the
path: shifting it sideways by :data:`PROBE_M`, along some direction ``u`` across the path and along ``-u`` too,
runs it into them. A pin in a blind or a through hole, a pin through two parts, a slider in a slot all are; a part
resting on a face, or beside one wall, is not. The engaged length is the furthest distance backed out along the path
at which that still holds (bisection to ``tol``), so it does not depend on the clearance the physics pieces keep nor
on hulls filling a hole: it is checked on the triangle meshes (FCL BVH), each offset inward by its penetration
tolerance so that touching faces do not count as collision (:mod:`mani_assembly.geometry.mesh_bvh`).
"""

from __future__ import annotations

from collections.abc import Sequence

import fcl
import numpy as np

from mani_assembly.geometry.collide import object_collides
from mani_assembly.geometry.joints import bisect_extent, frame_with_z
from mani_assembly.geometry.mesh_bvh import planning_mesh

PROBE_M = 0.002
"""Sideways shift (m) that must run the part into the fixed parts on both sides for it to count as inside a hole:
more than the gap a CAD model leaves in a sliding fit, less than a pin's diameter."""
PLACEMENT_M = 0.002
"""A step engaging less than this (m) is a placement, not an insertion (the planner warns and says so)."""
DIRECTIONS = 4
"""Axes across the path tried (each both ways): 0, 45, 90 and 135 degrees."""


def _manager(meshes: Sequence[tuple[np.ndarray, np.ndarray]]) -> fcl.DynamicAABBTreeCollisionManager:
    manager = fcl.DynamicAABBTreeCollisionManager()
    manager.registerObjects([fcl.CollisionObject(planning_mesh(v, f)[0]) for v, f in meshes])
    manager.setup()
    return manager


def engaged_length_exact(
    moving: tuple[np.ndarray, np.ndarray],
    fixed: Sequence[tuple[np.ndarray, np.ndarray]],
    direction: np.ndarray,
    max_length: float,
    probe: float = PROBE_M,
    tol: float = 2.5e-4,
) -> float:
    """How far (m) the part travels inside the fixed parts' holes along its insertion ``direction`` (unit, the way
    it goes in), up to ``max_length`` (its insertion path's length).

    ``moving``: the part's welded mesh ``(vertices, faces)`` at its assembled pose; ``fixed``: the meshes of the
    parts already assembled, same frame (metres). 0 if nothing holds it on both sides at the assembled pose.
    """
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    if not fixed:
        return 0.0
    obj = fcl.CollisionObject(planning_mesh(*moving)[0])
    manager = _manager(fixed)
    axes = frame_with_z(d)[:, :2]
    angles = np.pi * np.arange(DIRECTIONS) / DIRECTIONS
    across = [np.cos(a) * axes[:, 0] + np.sin(a) * axes[:, 1] for a in angles]

    def hits(offset: np.ndarray) -> bool:
        obj.setTransform(fcl.Transform(offset))
        return object_collides(obj, manager)

    def inside(s: float) -> bool:
        back = -d * s
        return any(hits(back + probe * u) and hits(back - probe * u) for u in across)

    return bisect_extent(inside, max_length, tol)[0]
