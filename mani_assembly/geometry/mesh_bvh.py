"""Exact mesh geometry for planning: FCL BVH meshes offset inward by a size-scaled penetration tolerance.

Contact is not collision: every part's surface is moved inward by its tolerance (:func:`penetration_tolerance`), so
two parts whose faces touch, or slide along each other, are ``tol_a + tol_b`` apart and never collide, while anything
that penetrates deeper than that does. Holes stay holes: the checks run on the triangle mesh itself (a BVH), not on
convex hulls that fill its cavities.

The tolerance is :data:`REL_TOLERANCE` of the part's bounding-box diagonal, at least :data:`MIN_TOLERANCE_M`: 50 um for
a 100 mm part. It covers what CAD exports put between mating faces: the chord error of a tessellated pin against a
differently tessellated hole (r (1 - cos(pi / n)): 7 um for r = 6 mm at 64 segments, 29 um at 32).
"""

from __future__ import annotations

import fcl
import numpy as np

REL_TOLERANCE = 5e-4
"""Penetration tolerance as a fraction of a part's bounding-box diagonal."""
MIN_TOLERANCE_M = 5e-6


def penetration_tolerance(vertices: np.ndarray) -> float:
    """The depth (same units as ``vertices``, metres in the planner) a part may be penetrated and still touch."""
    v = np.asarray(vertices, dtype=np.float64)
    return max(MIN_TOLERANCE_M, REL_TOLERANCE * float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))))


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit outward normals of the triangles (zero for degenerate ones)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def inward_offset(vertices: np.ndarray, faces: np.ndarray, distance: float) -> np.ndarray:
    """Vertices moved so that every face plane moves ``distance`` inward (least squares per vertex).

    At a vertex where up to three distinct planes meet (a box corner, an edge, a flat face) this is exact; where more
    meet (a cone's apex, a tessellated curve) it is the least-squares compromise, capped at 3 x ``distance``. The
    mesh must be welded (shared vertices): a vertex of an unwelded mesh sees one face and moves along its normal only.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    n = face_normals(v, f)
    a = np.zeros((len(v), 3, 3))
    b = np.zeros((len(v), 3))
    outer = np.einsum("fi,fj->fij", n, n)
    for k in range(3):
        np.add.at(a, f[:, k], outer)
        np.add.at(b, f[:, k], -distance * n)
    d = np.einsum("vij,vj->vi", np.linalg.pinv(a, rcond=1e-6, hermitian=True), b)
    length = np.linalg.norm(d, axis=1, keepdims=True)
    d = np.where(length > 3 * distance, d * (3 * distance / np.maximum(length, 1e-300)), d)
    return v + d


def bvh_model(vertices: np.ndarray, faces: np.ndarray) -> fcl.BVHModel:
    """An FCL triangle-mesh BVH (OBBRSS) of the mesh, for exact collision and distance queries."""
    model = fcl.BVHModel()
    model.beginModel(len(vertices), len(faces))
    model.addSubModel(np.ascontiguousarray(vertices, dtype=np.float64), np.ascontiguousarray(faces, dtype=np.int32))
    model.endModel()
    return model


def planning_mesh(
    vertices: np.ndarray, faces: np.ndarray, tolerance: float | None = None
) -> tuple[fcl.BVHModel, float]:
    """The BVH of a welded mesh offset inward by its penetration tolerance, and that tolerance."""
    tol = penetration_tolerance(vertices) if tolerance is None else float(tolerance)
    return bvh_model(inward_offset(vertices, faces, tol), faces), tol
