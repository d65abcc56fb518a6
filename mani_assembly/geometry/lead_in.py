"""A 45 deg lead-in chamfer around the opening of a hole: pure functions on the hole's contour.

Frame of every function here: the face with the opening is the plane ``z = 0``, the material is at ``z < 0`` and the
hole goes down ``-z``; the hole's contour is a counter-clockwise ``(N, 2)`` polygon (any unit, the caller's).

A lead-in of width ``chamfer`` bevels every wall of the hole by the plane through the wall's edge at depth
``chamfer`` and the same edge moved ``chamfer`` outwards on the face (:func:`lead_in_contour`, a miter offset, so
each bevel is one flat face). The material under the bevels is one convex wedge per hole edge
(:func:`lead_in_wedges`); the air above them is one convex prism per edge (:func:`lead_in_air`), for cutting the
solid independently of the pieces, so that comparing the two volumes checks both.
"""

from __future__ import annotations

import numpy as np


def edge_normals(polygon: np.ndarray) -> np.ndarray:
    """Outward unit normals ``(N, 2)`` of the edges of a counter-clockwise polygon (edge ``i`` from vertex ``i``)."""
    edges = np.roll(polygon, -1, axis=0) - polygon
    return np.column_stack([edges[:, 1], -edges[:, 0]]) / np.linalg.norm(edges, axis=1, keepdims=True)


def miter_offset(polygon: np.ndarray, distance: float) -> np.ndarray:
    """Every edge of a counter-clockwise polygon ``(N, 2)`` moved ``distance`` outwards, vertex by vertex (miter):
    vertex ``i`` of the result is where the moved edges ``i-1`` and ``i`` meet, so edge ``i`` keeps its index."""
    normals = edge_normals(polygon)
    before, after = np.roll(normals, 1, axis=0), normals
    return polygon + distance * (before + after) / (1.0 + (before * after).sum(axis=1, keepdims=True))


def ccw_polygon(points: np.ndarray) -> np.ndarray:
    """The polygon ``(N, 2)`` in counter-clockwise order (reversed if its signed area is negative)."""
    points = np.asarray(points, dtype=np.float64)
    x, y = points[:, 0], points[:, 1]
    area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    return points if area > 0 else points[::-1]


def _convex_ccw(points: np.ndarray) -> bool:
    """Whether a polygon (repeated vertices allowed) is strictly convex and counter-clockwise."""
    keep = [p for k, p in enumerate(points) if np.linalg.norm(p - points[k - 1]) > 1e-9]
    n = len(keep)
    return n >= 3 and all(
        np.cross(keep[(k + 1) % n] - keep[k], keep[(k + 2) % n] - keep[(k + 1) % n]) > 1e-12 for k in range(n)
    )


def _line_intersection(p: np.ndarray, d: np.ndarray, q: np.ndarray, e: np.ndarray) -> np.ndarray:
    t = np.linalg.solve(np.column_stack([d, -e]), q - p)[0]
    return p + t * d


def lead_in_contour(hole: np.ndarray, chamfer: float) -> np.ndarray:
    """The opening's contour on the face ``(N, 2)``: vertex ``i`` above hole vertex ``i``.

    Each hole edge ``i`` rises to its miter offset by ``chamfer``: the bevel of edge ``i`` is the 45 deg plane
    through it. An edge too short for that (its bevel would turn over, as at the tiny edges where a circle meets a
    square) rises to a point instead, where its neighbours' bevels meet: a small steeper facet. Raises
    ``ValueError`` if a bevel still is not a convex face.
    """
    if chamfer <= 0.0:
        raise ValueError(f"a lead-in chamfer must be positive, got {chamfer}")
    hole = np.asarray(hole, dtype=np.float64)
    n = len(hole)
    top = miter_offset(hole, chamfer)
    edges = np.roll(hole, -1, axis=0) - hole
    normals = edge_normals(hole)

    def bevel(i: int) -> np.ndarray:
        j = (i + 1) % n
        return np.array([hole[i], top[i], top[j], hole[j]])  # counter-clockwise

    for _ in range(n):
        bad = [i for i in range(n) if not _convex_ccw(bevel(i)) or np.dot(top[(i + 1) % n] - top[i], edges[i]) < 0]
        if not bad:
            return top
        i = bad[0]
        before, after = (i - 1) % n, (i + 1) % n
        point = _line_intersection(
            hole[before] + chamfer * normals[before],
            edges[before],
            hole[after] + chamfer * normals[after],
            edges[after],
        )
        top[i] = top[after] = point
    raise ValueError(f"a {chamfer} chamfer is too wide for the hole: bevels {bad} are not convex")


def lead_in_wedges(hole: np.ndarray, top: np.ndarray, chamfer: float) -> list[np.ndarray]:
    """The material under each bevel: one convex wedge ``(M, 3)`` per hole edge, ``z in [-chamfer, 0]``.

    Together with the face slab ``z in [-chamfer, 0]`` minus the opening ``top``, they are the chamfered top of the
    holed material.
    """
    wedges = []
    for i in range(len(hole)):
        j = (i + 1) % len(hole)
        corners = [(*hole[i], -chamfer), (*hole[j], -chamfer)]
        corners += [(*top[k], z) for k in (i, j) for z in (-chamfer, 0.0)]
        wedges.append(np.unique(np.round(np.array(corners), 9), axis=0))
    return wedges


def lead_in_air(hole: np.ndarray, top: np.ndarray, chamfer: float, above: float = 1.0) -> list[np.ndarray]:
    """The air above each bevel, up to ``above`` over the face: one convex point set ``(8, 3)`` per hole edge."""
    air = []
    for i in range(len(hole)):
        j = (i + 1) % len(hole)
        low = [(*hole[i], -chamfer), (*hole[j], -chamfer)]
        rim = [(*top[i], 0.0), (*top[j], 0.0)]
        over = [(*p, above) for p in (hole[i], hole[j], top[i], top[j])]
        air.append(np.array(low + rim + over, dtype=np.float64))
    return air


__all__ = ["ccw_polygon", "edge_normals", "lead_in_air", "lead_in_contour", "lead_in_wedges", "miter_offset"]
