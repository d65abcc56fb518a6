"""FCL collision, for the planner and the simulator's fixture checks: exact part meshes and convex pieces, both
shrunk by a touching tolerance, and straight-line path checks.

Parts are checked against each other (paths, removals, carried parts) as their exact triangle meshes (FCL BVH, see
:mod:`mani_assembly.geometry.mesh_bvh`), offset inward by a tolerance that scales with the part's size: holes stay
holes, touching and sliding faces do not collide, penetration deeper than the two parts' tolerances does. Convex
pieces (the physics' collision shapes, fixtures, the robot) are shrunk by :data:`TOUCH_TOLERANCE_M` (faces moved
inward, exactly, by halfspace intersection).
"""

from __future__ import annotations

from collections.abc import Sequence

import fcl
import numpy as np
from scipy.spatial import ConvexHull, HalfspaceIntersection

from mani_assembly.geometry.mesh_bvh import planning_mesh

TOUCH_TOLERANCE_M = 1e-5
"""Each piece is shrunk by this much (m): penetration up to twice this is treated as touching."""


def convex_hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(vertices, faces, equations)`` of the convex hull of ``points``: triangles wound outward, and the outward
    facet planes ``n . x + c <= 0`` (qhull, without building a trimesh)."""
    pts = np.asarray(points, dtype=np.float64)
    hull = ConvexHull(pts)
    used = np.unique(hull.simplices)
    remap = np.full(len(pts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    verts = pts[used]
    faces = remap[hull.simplices]
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    inward = np.einsum("ij,ij->i", np.cross(b - a, c - a), hull.equations[:, :3]) < 0
    faces[inward] = faces[inward][:, [0, 2, 1]]
    return verts, faces, hull.equations


def shrink_convex(points: np.ndarray, offset: float) -> np.ndarray:
    """The vertices of a convex hull with every face moved inward by ``offset`` (same units)."""
    verts, _, equations = convex_hull(points)
    halfspaces = equations.copy()
    halfspaces[:, 3] += offset  # n . x + c + offset <= 0: each plane moved inward by offset
    interior = verts.mean(axis=0)
    if np.any(halfspaces[:, :3] @ interior + halfspaces[:, 3] >= 0):
        raise ValueError(f"shrink_convex: piece is thinner than 2 x {offset:g}")
    return np.asarray(HalfspaceIntersection(halfspaces, interior).intersections)


def fcl_convex(points: np.ndarray) -> fcl.Convex:
    verts, faces, _ = convex_hull(points)
    flat = np.column_stack([np.full(len(faces), 3), faces]).ravel()
    return fcl.Convex(verts, len(faces), flat)


def fcl_transform(matrix: np.ndarray | None) -> fcl.Transform:
    if matrix is None:
        return fcl.Transform()
    return fcl.Transform(np.asarray(matrix[:3, :3], dtype=np.float64), np.asarray(matrix[:3, 3], dtype=np.float64))


_SCRATCH = fcl.Transform()


class Body:
    """A rigid set of FCL geometries with one pose (4x4, world); geometries are given in the body frame."""

    def __init__(self, geoms: Sequence[fcl.CollisionGeometry], locals_: Sequence[np.ndarray] | None = None):
        self.geoms = list(geoms)
        self.locals = [np.eye(4) for _ in self.geoms] if locals_ is None else [np.asarray(m) for m in locals_]
        self.objects = [fcl.CollisionObject(g, fcl_transform(m)) for g, m in zip(self.geoms, self.locals, strict=True)]
        self.manager = fcl.DynamicAABBTreeCollisionManager()
        self.manager.registerObjects(self.objects)
        self.manager.setup()
        self.pose = np.eye(4)
        self._pose_key = self.pose.tobytes()
        self.tolerance = 0.0  # penetration treated as touching, for exact meshes (:func:`mesh_body`)
        self._plain = all(np.array_equal(m, np.eye(4)) for m in self.locals)  # every geometry at the body origin

    def set_pose(self, pose: np.ndarray) -> Body:
        pose = np.asarray(pose, dtype=np.float64)
        key = pose.tobytes()  # compared as bytes: a twentieth of np.array_equal's cost
        if key == self._pose_key:
            return self  # already there: the broadphase is up to date
        self.pose, self._pose_key = pose.copy(), key
        tf = _SCRATCH  # filled in place (python-fcl's Transform(R, t) constructor is the slow part); objects copy it
        if self._plain:
            tf.setRotation(self.pose[:3, :3])
            tf.setTranslation(self.pose[:3, 3])
            for obj in self.objects:
                obj.setTransform(tf)
        else:
            for obj, local in zip(self.objects, self.locals, strict=True):
                m = self.pose @ local
                tf.setRotation(m[:3, :3])
                tf.setTranslation(m[:3, 3])
                obj.setTransform(tf)
        self.manager.update()
        return self


def shrunk_hulls(pieces: Sequence[np.ndarray], tolerance: float = TOUCH_TOLERANCE_M) -> list[tuple]:
    """``(vertices, faces)`` of every piece's convex hull, shrunk by ``tolerance`` (computed once, reused); a sliver
    thinner than twice that (left by shrinking an exact decomposition for a clearance) is kept as it is."""
    out = []
    for p in pieces:
        try:
            p = shrink_convex(p, tolerance)
        except ValueError:
            pass
        verts, faces, _ = convex_hull(p)
        out.append((verts, faces))
    return out


def hulls_body(hulls: Sequence[tuple], transform: np.ndarray | None = None) -> Body:
    """A body of convex hulls, their vertices moved by the rigid ``transform`` (4x4) into the body frame."""
    geoms = []
    for verts, faces in hulls:
        v = verts if transform is None else verts @ transform[:3, :3].T + transform[:3, 3]
        flat = np.column_stack([np.full(len(faces), 3), faces]).ravel()
        geoms.append(fcl.Convex(np.ascontiguousarray(v, dtype=np.float64), len(faces), flat))
    return Body(geoms)


def pieces_body(pieces: Sequence[np.ndarray], tolerance: float = TOUCH_TOLERANCE_M) -> Body:
    """A body of shrunk convex pieces (metres, body frame)."""
    return hulls_body(shrunk_hulls(pieces, tolerance))


def mesh_body(
    vertices: np.ndarray, faces: np.ndarray, transform: np.ndarray | None = None, tolerance: float | None = None
) -> Body:
    """A body of one exact triangle mesh (metres; a welded mesh), moved by the rigid ``transform`` into the body
    frame and offset inward by its penetration tolerance (``body.tolerance``)."""
    v = np.asarray(vertices, dtype=np.float64)
    if transform is not None:
        v = v @ transform[:3, :3].T + transform[:3, 3]
    model, tol = planning_mesh(v, faces, tolerance)
    body = Body([model])
    body.tolerance = tol
    return body


def rigid_inverse(m: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform (rotation transposed), without a general matrix inverse."""
    out = np.eye(4)
    out[:3, :3] = m[:3, :3].T
    out[:3, 3] = -m[:3, :3].T @ m[:3, 3]
    return out


def group_manager(bodies: Sequence[Body]) -> fcl.DynamicAABBTreeCollisionManager:
    """One broadphase manager over the objects of several bodies (at their current poses)."""
    manager = fcl.DynamicAABBTreeCollisionManager()
    manager.registerObjects([o for b in bodies for o in b.objects])
    manager.setup()
    return manager


_COLLISION_REQUEST = fcl.CollisionRequest()  # read, never written, by every query below


def _first_collision(o1: fcl.CollisionObject, o2: fcl.CollisionObject, cdata: fcl.CollisionData) -> bool:
    """A broadphase callback that stops at the first colliding pair (python-fcl's default one tests every pair whose
    boxes overlap, because its stop rule counts contacts, which a boolean query does not ask for)."""
    fcl.collide(o1, o2, cdata.request, cdata.result)
    return cdata.result.is_collision


def collides(a: fcl.DynamicAABBTreeCollisionManager, b: fcl.DynamicAABBTreeCollisionManager) -> bool:
    """Whether any object of ``a`` overlaps any object of ``b``."""
    data = fcl.CollisionData(_COLLISION_REQUEST, fcl.CollisionResult())
    a.collide(b, data, _first_collision)
    return bool(data.result.is_collision)


def object_collides(obj: fcl.CollisionObject, manager: fcl.DynamicAABBTreeCollisionManager) -> bool:
    """Whether ``obj`` (at its current transform) overlaps any object of ``manager``."""
    data = fcl.CollisionData(_COLLISION_REQUEST, fcl.CollisionResult())
    manager.collide(obj, data, _first_collision)
    return bool(data.result.is_collision)


def distance(a: fcl.DynamicAABBTreeCollisionManager, b: fcl.DynamicAABBTreeCollisionManager) -> float:
    """Smallest distance between two managers (-1 or <= 0 when they overlap)."""
    data = fcl.DistanceData()
    a.distance(b, data, fcl.defaultDistanceCallback)
    return float(data.result.min_distance)


def farther_than(a: fcl.DynamicAABBTreeCollisionManager, b: fcl.DynamicAABBTreeCollisionManager, limit: float) -> bool:
    """Whether two managers are at least ``limit`` apart (``distance(a, b) >= limit``), found without the distance:
    the broadphase skips every pair of objects whose boxes are ``limit`` or more apart, and the search stops at the
    first pair closer than that. Far apart, it reads one pair instead of all (the planner's transit clearance)."""
    if limit <= 0.0:  # every box pair is at least 0 apart: nothing would be looked at
        return not collides(a, b)
    data = fcl.DistanceData()
    close = [False]

    def callback(o1, o2, cdata) -> tuple[bool, float]:
        fcl.distance(o1, o2, cdata.request, cdata.result)
        if cdata.result.min_distance < limit:
            close[0] = True
            return True, cdata.result.min_distance
        return False, limit  # the bound the broadphase prunes by

    a.distance(b, data, callback)
    return not close[0]


def translation(offset: np.ndarray) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, 3] = offset
    return matrix


def removal_length(moving_vertices: np.ndarray, fixed_pieces: Sequence[np.ndarray], direction: np.ndarray) -> float:
    """How far ``moving`` must travel along ``direction`` until nothing of ``fixed`` lies ahead of it (then it is free).

    A fixed piece whose projection (bounding box in the plane normal to ``direction``) misses the moving part's can
    never be hit by this translation and is ignored.
    """
    d = np.asarray(direction, dtype=np.float64)
    helper = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(d, helper)
    u /= np.linalg.norm(u)
    v = np.cross(d, u)
    plane = np.column_stack([u, v])
    m2 = moving_vertices @ plane
    lo, hi = m2.min(axis=0), m2.max(axis=0)
    ahead = -np.inf
    for piece in fixed_pieces:
        p2 = piece @ plane
        if np.all(p2.max(axis=0) > lo - 1e-9) and np.all(p2.min(axis=0) < hi + 1e-9):
            ahead = max(ahead, float((piece @ d).max()))
    if not np.isfinite(ahead):
        return 0.0
    return max(0.0, ahead - float((moving_vertices @ d).min()))


def sweep_clear(
    moving: Body,
    fixed: fcl.DynamicAABBTreeCollisionManager,
    start_pose: np.ndarray,
    direction: np.ndarray,
    length: float,
    min_step: float,
) -> tuple[bool, float, int]:
    """Translate ``moving`` from ``start_pose`` along ``direction`` by ``length``; is it collision-free?

    Conservative advancement: from a configuration at distance ``d`` the body can move ``d`` without collision, so the
    step is ``max(d, min_step)``; ``min_step`` is below half the joint clearance, so no sliver of a wall is skipped.
    Returns ``(clear, travelled, queries)``: where it was blocked and how many distance queries were made.
    """
    direction = np.asarray(direction, dtype=np.float64)
    t, queries = 0.0, 0
    while True:
        moving.set_pose(translation(direction * t) @ start_pose)
        d = distance(moving.manager, fixed)
        queries += 1
        if d <= 0.0:
            return False, t, queries
        if t >= length:
            return True, t, queries
        t = min(length, t + max(0.95 * d, min_step))
