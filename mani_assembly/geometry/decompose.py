"""Exact convex decomposition of a 2D region (polygon with holes) and its extrusion into convex prisms.

A peg or a board hole is an extrusion, so its exact collision geometry is the extrusion of an exact convex
decomposition of its 2D profile: triangulate the region, then remove diagonals while the merged polygons stay convex
(Hertel-Mehlhorn). Measured on this project's machines: 4-27 pieces in 0.01-0.07 s, with zero intrusion into the
clearance, where CoACD intrudes up to 2 mm into a 3-prong hole (see docs/physics.md).
"""

from __future__ import annotations

import numpy as np
from manifold3d import CrossSection, triangulate

_CONVEX_EPS = 1e-9


def _signed_area(points: np.ndarray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _is_convex(points: np.ndarray, eps: float) -> bool:
    """True if the closed CCW polygon turns left (or goes straight) at every vertex."""
    edges = np.roll(points, -1, axis=0) - points
    cross = edges[:, 0] * np.roll(edges[:, 1], -1) - edges[:, 1] * np.roll(edges[:, 0], -1)
    return bool(np.all(cross >= -eps))


def _drop_collinear(points: np.ndarray, eps: float) -> np.ndarray:
    prev_edge = points - np.roll(points, 1, axis=0)
    next_edge = np.roll(points, -1, axis=0) - points
    cross = prev_edge[:, 0] * next_edge[:, 1] - prev_edge[:, 1] * next_edge[:, 0]
    keep = np.abs(cross) > eps
    return points[keep] if keep.sum() >= 3 else points


def _internal_edges(triangles: list[list[int]]) -> list[tuple[int, int]]:
    directed = {(a, b) for t in triangles for a, b in zip(t, t[1:] + t[:1])}
    return sorted({(min(a, b), max(a, b)) for (a, b) in directed if (b, a) in directed})


def _merge_once(
    pieces: list[list[int]], verts: np.ndarray, diagonals: list[tuple[int, int]], eps: float
) -> list[list[int]]:
    """One Hertel-Mehlhorn pass: visit ``diagonals`` in order, merge the two sides when the union is convex."""
    pieces = [list(p) for p in pieces]
    alive = [True] * len(pieces)
    edge_owner: dict[tuple[int, int], int] = {}
    for k, piece in enumerate(pieces):
        for a, b in zip(piece, piece[1:] + piece[:1]):
            edge_owner[(a, b)] = k
    for a, b in diagonals:
        p, q = edge_owner.get((a, b)), edge_owner.get((b, a))
        if p is None or q is None or p == q or not (alive[p] and alive[q]):
            continue
        pp, qq = pieces[p], pieces[q]
        # rotate p to start at b and end at a; q to start at a and end at b
        ip = pp.index(b)
        p_rot = pp[ip:] + pp[:ip]
        iq = qq.index(a)
        q_rot = qq[iq:] + qq[:iq]
        if p_rot[-1] != a or q_rot[-1] != b:
            continue
        merged = p_rot + q_rot[1:-1]
        if len(set(merged)) != len(merged) or not _is_convex(verts[merged], eps):
            continue
        pieces[p] = merged
        alive[q] = False
        del edge_owner[(a, b)], edge_owner[(b, a)]
        for u, v in zip(merged, merged[1:] + merged[:1]):
            edge_owner[(u, v)] = p
    return [pc for pc, ok in zip(pieces, alive) if ok]


def convex_decomposition_2d(region: CrossSection, tries: int = 64, seed: int = 0) -> list[np.ndarray]:
    """Exact convex decomposition of a 2D region into non-overlapping convex polygons (CCW, ``(N, 2)`` arrays).

    The union of the pieces is exactly the region: no vertex is moved, so a hole keeps its clearance to the micron.
    Hertel-Mehlhorn over ``tries`` random diagonal orders (seeded, so the result is deterministic); the run with the
    fewest pieces wins, ties broken by the largest smallest-piece area (fewer slivers).
    """
    polygons = [np.asarray(p, dtype=np.float64) for p in region.to_polygons()]
    if not polygons:
        raise ValueError("convex_decomposition_2d: the region is empty")
    verts = np.concatenate(polygons)
    scale = float(np.ptp(verts, axis=0).max())
    eps = _CONVEX_EPS * scale * scale
    triangles = [list(map(int, t)) for t in np.asarray(triangulate(polygons))]
    for t in triangles:
        if _signed_area(verts[t]) < 0:
            t.reverse()
    triangles = [t for t in triangles if abs(_signed_area(verts[t])) > eps]
    diagonals = _internal_edges(triangles)
    rng = np.random.default_rng(seed)
    best, best_key = None, None
    for k in range(max(1, tries)):
        order = np.arange(len(diagonals)) if k == 0 else rng.permutation(len(diagonals))
        pieces = _merge_once(triangles, verts, [diagonals[i] for i in order], eps)
        key = (len(pieces), -min(abs(_signed_area(verts[p])) for p in pieces))
        if best_key is None or key < best_key:
            best, best_key = pieces, key
    return [_drop_collinear(verts[p], eps) for p in best]


def extrude_convex_2d(polygon: np.ndarray, z_min: float, z_max: float) -> np.ndarray:
    """A convex polygon ``(N, 2)`` extruded between two heights: the ``(2N, 3)`` vertices of a convex prism."""
    polygon = np.asarray(polygon, dtype=np.float64)
    if not z_max > z_min:
        raise ValueError(f"extrude_convex_2d: z_max ({z_max}) must exceed z_min ({z_min})")
    n = len(polygon)
    bottom = np.column_stack([polygon, np.full(n, z_min)])
    top = np.column_stack([polygon, np.full(n, z_max)])
    return np.concatenate([bottom, top])


def extrude_region(region: CrossSection, z_min: float, z_max: float, tries: int = 64) -> list[np.ndarray]:
    """Exact convex pieces of ``region`` extruded from ``z_min`` to ``z_max``."""
    return [extrude_convex_2d(p, z_min, z_max) for p in convex_decomposition_2d(region, tries=tries)]
