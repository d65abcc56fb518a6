"""The verification gate for collision pieces (python-fcl): clearance kept, volume matched, nothing degenerate.

Every asset build runs it and so do the tests; a failure raises :class:`GeometryError` naming the part, the piece
and the measured number, so a bad asset never reaches the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import fcl
import numpy as np
import trimesh

from mani_assembly.geometry.errors import GeometryError
from mani_assembly.geometry.pieces import pieces_to_manifold, transform_points


@dataclass(frozen=True)
class PieceDistance:
    """Closest pair between two piece sets: the distance and the indices of the two pieces."""

    distance: float
    index_a: int
    index_b: int


def _fcl_convex(points: np.ndarray) -> fcl.CollisionObject:
    hull = trimesh.convex.convex_hull(points)
    faces = np.column_stack([np.full(len(hull.faces), 3), hull.faces]).ravel()
    return fcl.CollisionObject(fcl.Convex(np.asarray(hull.vertices, dtype=np.float64), len(hull.faces), faces))


def min_distance(
    pieces_a: list[np.ndarray],
    pieces_b: list[np.ndarray],
    transform_a: np.ndarray | None = None,
    transform_b: np.ndarray | None = None,
) -> PieceDistance:
    """Smallest distance between any piece of ``a`` and any piece of ``b`` (each posed by a 4x4 transform).

    Overlapping pieces give a distance <= 0. Uses FCL's GJK on the convex hulls.
    """
    objs_a = [_fcl_convex(transform_points(p, transform_a)) for p in pieces_a]
    objs_b = [_fcl_convex(transform_points(p, transform_b)) for p in pieces_b]
    request = fcl.DistanceRequest(enable_nearest_points=False, gjk_solver_type=fcl.GJKSolverType.GST_INDEP)
    best = PieceDistance(np.inf, -1, -1)
    for i, oa in enumerate(objs_a):
        for j, ob in enumerate(objs_b):
            d = fcl.distance(oa, ob, request, fcl.DistanceResult())
            if d < best.distance:
                best = PieceDistance(float(d), i, j)
    return best


def piece_width(points: np.ndarray) -> float:
    """Smallest extent of a convex point set along any of its hull's face normals."""
    hull = trimesh.convex.convex_hull(points)
    extents = hull.vertices @ hull.face_normals.T
    return float((extents.max(axis=0) - extents.min(axis=0)).min())


def check_pieces(
    name: str,
    pieces: list[np.ndarray],
    reference_volume: float,
    volume_tolerance: float = 0.02,
    min_width: float = 1e-5,
    lowest_volume: float | None = None,
) -> dict[str, float]:
    """Check that convex pieces are sound and together fill ``reference_volume`` (same units cubed).

    Raises :class:`GeometryError` if a piece is degenerate (fewer than 4 points, zero volume or thinner than
    ``min_width``) or the volume of the union differs from the reference by more than ``volume_tolerance`` (of the
    reference). With ``lowest_volume``, any volume from it up to ``reference_volume`` is right (pieces pulled back
    from their neighbours where the parts meet lose between nothing and half the clearance times the whole area),
    and the error is measured to the nearer end. Returns the measured numbers.
    """
    if not pieces:
        raise GeometryError(f"{name}: no collision pieces")
    for k, piece in enumerate(pieces):
        piece = np.asarray(piece)
        if piece.ndim != 2 or piece.shape[1] != 3 or len(piece) < 4 or not np.all(np.isfinite(piece)):
            raise GeometryError(f"{name}: piece {k} is not a finite (N>=4, 3) point set (shape {piece.shape})")
        width = piece_width(piece)
        if width < min_width:
            raise GeometryError(f"{name}: piece {k} is degenerate: {width:.3g} thick (minimum {min_width:.3g})")
    union_volume = pieces_to_manifold(pieces).volume()
    lo = reference_volume if lowest_volume is None else min(lowest_volume, reference_volume)
    error = max(lo - union_volume, union_volume - reference_volume, 0.0) / reference_volume
    if error > volume_tolerance:
        expected = f"{reference_volume:.6g}" if lowest_volume is None else f"{lo:.6g} to {reference_volume:.6g}"
        raise GeometryError(
            f"{name}: union of {len(pieces)} pieces has volume {union_volume:.6g}, reference {expected} "
            f"({100 * error:.2f} % off, tolerance {100 * volume_tolerance:.1f} %)"
        )
    return {"pieces": float(len(pieces)), "union_volume": union_volume, "volume_error": error}


def check_clearance(
    name: str,
    moving: list[np.ndarray],
    fixed: list[np.ndarray],
    clearance: float,
    transform_moving: np.ndarray | None = None,
    transform_fixed: np.ndarray | None = None,
    fraction: float = 0.8,
) -> PieceDistance:
    """Check that ``moving`` at its posed (e.g. fully inserted) pose keeps ``fraction * clearance`` to ``fixed``."""
    d = min_distance(moving, fixed, transform_moving, transform_fixed)
    if d.distance < fraction * clearance:
        raise GeometryError(
            f"{name}: gap {d.distance:.6g} between moving piece {d.index_a} and fixed piece {d.index_b} is below "
            f"{fraction} x clearance = {fraction * clearance:.6g}"
        )
    return d
