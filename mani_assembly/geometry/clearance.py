"""Clearance made where parts meet: convex pieces pulled back from their neighbours, and the gap they keep.

CAD is drawn with touching faces; the physics needs a gap there (docs/physics.md). :func:`contact_clearance` moves
inward, by ``offset``, exactly those faces of a part's convex pieces that have another part in front of them (within
``offset``, at the assembled pose): a slider's faces on the channel floor, against the channel walls and around the
pins move, its free top and ends stay. Each piece stays convex (a halfspace intersection of its own face planes), so
two touching parts treated this way keep ``2 x offset`` between their pieces. The visual meshes are not touched.

:func:`worst_gap` measures what the gate checks: the smallest distance from any piece to any other part's exact mesh,
with the place (coordinates) where it is smallest.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import fcl
import numpy as np
import trimesh
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection

from mani_assembly.geometry.collide import convex_hull, fcl_convex
from mani_assembly.geometry.mesh_bvh import bvh_model
from mani_assembly.geometry.verify import piece_width


@dataclass(frozen=True)
class Gap:
    """The closest approach of a part's pieces to another part: its name, the distance (negative: they overlap),
    the piece, and a point of the place (same units as the pieces)."""

    neighbour: str
    distance: float
    piece: int
    point: tuple[float, float, float]


def _interior(halfspaces: np.ndarray) -> np.ndarray | None:
    """A point strictly inside ``A x + b <= 0`` (the centre of the largest ball), or None if there is none."""
    a, b = halfspaces[:, :3], halfspaces[:, 3]
    norm = np.linalg.norm(a, axis=1)
    res = linprog(
        np.array([0.0, 0.0, 0.0, -1.0]),
        A_ub=np.column_stack([a, norm]),
        b_ub=-b,
        bounds=[(None, None)] * 3 + [(0.0, None)],
        method="highs",
    )
    if not res.success or res.x[3] <= 1e-12:
        return None
    return res.x[:3]


def _polytope(halfspaces: np.ndarray) -> np.ndarray | None:
    """The vertices of the bounded polytope ``A x + b <= 0``, or None if it is empty or flat."""
    point = _interior(halfspaces)
    if point is None:
        return None
    try:
        return np.asarray(HalfspaceIntersection(halfspaces, point).intersections)
    except (ValueError, RuntimeError):  # scipy's QhullError is a RuntimeError
        pass
    # Qhull can fail on near-duplicate halfspaces far from the origin (a 32-gon flange of a float32 STL, 124 rows,
    # metres: "large increase in qh.max_outside"); the same halfspaces moved to the interior point do not
    shifted = np.column_stack([halfspaces[:, :3], halfspaces[:, 3] + halfspaces[:, :3] @ point])
    try:
        return np.asarray(HalfspaceIntersection(shifted, np.zeros(3)).intersections) + point
    except (ValueError, RuntimeError):
        return None


def face_planes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """The hull vertices of a convex point set, its facet planes ``(F, 4)`` (``n . x + c <= 0`` inside) and the faces
    as groups of facet rows: qhull splits a face into coplanar triangles, and into near-coplanar ones where the
    vertices were rounded (a float32 STL); rows whose normals agree to 1e-3 and whose planes pass within 1e-6 of the
    piece's size of each other's vertices are one face."""
    verts, _, eq = convex_hull(points)
    tol = 1e-6 * float(np.ptp(verts, axis=0).max())
    centres = []
    for row in eq:
        d = np.abs(verts @ row[:3] + row[3])
        centres.append(verts[d <= max(tol, d.min())].mean(axis=0))
    groups: list[list[int]] = []
    for i, row in enumerate(eq):
        for g in groups:
            q = eq[g[0]]
            if row[:3] @ q[:3] > 1 - 1e-3 and abs(q[:3] @ centres[i] + q[3]) <= tol:
                g.append(i)
                break
        else:
            groups.append([i])
    return verts, eq, [np.asarray(g) for g in groups]


def _obj(points: np.ndarray) -> fcl.CollisionObject:
    return fcl.CollisionObject(fcl_convex(points))


def _front_hits(
    verts: np.ndarray,
    plane: np.ndarray,
    depth: float,
    touch: float,
    others: Sequence[fcl.CollisionObject],
) -> bool:
    """Whether another part reaches into the prism in front of a face (``plane``: ``n . x + c = 0``, the face
    its vertices among ``verts``): the face polygon, drawn in by ``2 x touch`` (by a quarter of its width where that
    is less: the facets of a finely tessellated bore), swept from ``touch`` behind it to ``depth`` in front."""
    n, c = plane[:3], plane[3]
    scale = float(np.ptp(verts, axis=0).max())
    on = verts[np.abs(verts @ n + c) <= 1e-6 * scale + 1e-12]
    if len(on) < 3:
        return False
    origin = on.mean(axis=0)
    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    try:
        edges = ConvexHull((on - origin) @ np.stack([u, v]).T).equations  # a . q + b <= 0 in the face's plane
    except (ValueError, RuntimeError):  # a face too thin for a polygon: nothing rests on it
        return False
    flat = (on - origin) @ np.stack([u, v]).T
    width = float(np.min(np.max(-(flat @ edges[:, :2].T + edges[:, 2]), axis=0)))  # the face's narrowest extent
    inset = min(2.0 * touch, 0.25 * width)
    m = edges[:, :1] * u + edges[:, 1:2] * v
    sides = np.column_stack([m, edges[:, 2] - m @ origin + inset])
    region = _polytope(np.vstack([sides, [*n, c - depth], [*(-n), -c - touch]]))
    if region is None:
        return False
    obj = _obj(region)
    return any(fcl.collide(obj, o, fcl.CollisionRequest(), fcl.CollisionResult()) > 0 for o in others)


def _volume(points: np.ndarray | None) -> float:
    if points is None:
        return 0.0
    try:
        return float(ConvexHull(points).volume)
    except (ValueError, RuntimeError):
        return 0.0


def _incident_faces(mesh: trimesh.Trimesh, point: np.ndarray, tri: int) -> list[int]:
    """``tri`` first, then the other faces of ``mesh`` that pass through ``point`` (within 1e-9 of the mesh's size),
    with a different normal: the faces that meet at an edge or a corner there."""
    tol = 1e-9 * float(np.ptp(mesh.vertices, axis=0).max())
    tris = np.asarray(mesh.triangles)
    near = np.flatnonzero(np.all((tris.min(axis=1) - tol <= point) & (point <= tris.max(axis=1) + tol), axis=1))
    normals = np.asarray(mesh.face_normals)
    out = [tri]
    if len(near):
        d = np.linalg.norm(
            trimesh.triangles.closest_point(tris[near], np.repeat([point], len(near), 0)) - point, axis=1
        )
        for k in near[d <= tol]:
            if all(normals[k] @ normals[j] < 1 - 1e-6 for j in out):
                out.append(int(k))
    return out


def _near(points: np.ndarray, bounds: Mapping[str, np.ndarray], margin: float) -> list[str]:
    lo, hi = points.min(axis=0) - margin, points.max(axis=0) + margin
    return [n for n, b in bounds.items() if not (np.any(b[0] > hi) or np.any(b[1] < lo))]


@dataclass
class ClearanceReport:
    """What :func:`contact_clearance` did to one part's pieces."""

    faces_moved: int = 0  # faces with another part in front of them, moved in by the offset
    clips: int = 0  # planes added where another part meets a piece at an edge or a corner
    dropped: int = 0  # pieces with less than the minimum width left
    dropped_volume: float = 0.0  # what they held (units cubed)
    largest_drop: Gap | None = None  # where the largest of them met another part


def contact_clearance(
    pieces: Sequence[np.ndarray],
    others: Mapping[str, trimesh.Trimesh],
    offset: float,
    touch: float = 0.0,
    min_width: float = 1e-5,
    max_clips: int = 8,
) -> tuple[list[np.ndarray], ClearanceReport]:
    """Each convex piece pulled back by ``offset`` from every other part where they meet; returns the pieces and
    what was done.

    ``others``: the other parts' exact meshes (same frame and units). ``touch``: how far a neighbour may already
    overlap the piece (the two parts' penetration tolerances: tessellated pins in tessellated holes). First, every
    face with another part in front of it (within ``offset``, over the face drawn in by ``2 x touch``, or a quarter of
    its width if less) moves inward
    by ``offset``: a slider's faces on the channel floor, against the channel's walls and around the pins move, its
    free top and ends stay, and a face between two pieces of the same part stays. Then, while a piece comes closer
    than ``0.8 x offset`` to another part (which meets it at an edge or a corner: the tip of a wedge at a bore),
    the piece is cut by the plane ``offset`` off that part's face at the closest place (at most ``max_clips`` cuts).
    A piece with less than ``min_width`` left is dropped; the caller's volume check sees what it held.
    """
    objects = {
        n: fcl.CollisionObject(bvh_model(np.asarray(m.vertices), np.asarray(m.faces))) for n, m in others.items()
    }
    bounds = {n: np.asarray(m.bounds) for n, m in others.items()}
    out, report = [], ClearanceReport()
    largest = 0.0
    for p in pieces:
        verts, eq, faces = face_planes(p)
        names = _near(verts, bounds, offset + touch)
        if not names:
            out.append(np.asarray(p))
            continue
        near = {n: objects[n] for n in names}
        hs, moved = _faces_moved_in(verts, eq, faces, offset, touch, list(near.values()))
        report.faces_moved += moved
        result, clips = _clipped(hs, near, others, offset, max_clips)
        report.clips += clips
        if result is not None and piece_width(result) >= min_width:
            out.append(result)
            continue
        volume = float(ConvexHull(verts).volume)
        report.dropped += 1
        report.dropped_volume += volume
        if report.largest_drop is None or volume > largest:
            largest = volume
            report.largest_drop = worst_gap([verts], near)
    return out, report


def _faces_moved_in(
    verts: np.ndarray,
    eq: np.ndarray,
    faces: list[np.ndarray],
    offset: float,
    touch: float,
    near: Sequence[fcl.CollisionObject],
) -> tuple[np.ndarray, int]:
    """A piece's halfspaces (its face planes ``eq``, :func:`face_planes`) with every face that has one of ``near``
    in front of it (:func:`_front_hits`) moved inward by ``offset``; and how many faces moved."""
    hs = eq.copy()
    moved = 0
    for f in faces:
        if _front_hits(verts, eq[f[0]], offset, touch, near):
            hs[f, 3] += offset
            moved += 1
    return hs, moved


def _clipped(
    hs: np.ndarray,
    near: Mapping[str, fcl.CollisionObject],
    others: Mapping[str, trimesh.Trimesh],
    offset: float,
    max_clips: int,
) -> tuple[np.ndarray | None, int]:
    """The piece ``hs`` (halfspaces) as a polytope, cut while it comes closer than ``0.8 x offset`` to one of
    ``near`` (whose exact mesh in ``others`` meets it at an edge or a corner) by the plane ``offset`` off that mesh's
    face at the closest place, at most ``max_clips`` times; and the cuts made (None: nothing left)."""
    result = _polytope(hs)
    clips = 0
    for _ in range(max_clips):
        if result is None:
            break
        gap = worst_gap([result], near)
        if gap is None or gap.distance >= 0.8 * offset:
            break
        hs, result = _least_cut(others[gap.neighbour], hs, np.asarray([gap.point]), offset)
        clips += 1
    return result, clips


def _least_cut(
    mesh: trimesh.Trimesh, hs: np.ndarray, point: np.ndarray, offset: float
) -> tuple[np.ndarray, np.ndarray | None]:
    """``hs`` with the plane ``offset`` off one of the faces of ``mesh`` at its closest place to ``point`` (1x3)
    added, and the polytope left: of the faces that meet there, the one whose plane cuts the least off."""
    closest, _, tri = trimesh.proximity.closest_point(mesh, point)
    q = closest[0]
    cuts = []
    for k in _incident_faces(mesh, q, int(tri[0])):  # keep m . (x - q) >= offset
        m = np.asarray(mesh.face_normals)[k]
        cut = np.vstack([hs, [*(-m), float(m @ q) + offset]])
        kept = _polytope(cut)
        cuts.append((_volume(kept), -len(cuts), cut, kept))
    # where the closest place is an edge or a corner of the other part, the face whose plane cuts the least
    # off the piece (the shaft's side, not its end, for a wedge of a top shell at a stick's bore: the end's
    # plane cut 90 % of the piece away)
    _, _, hs, kept = max(cuts, key=lambda c: c[:2])
    return hs, kept


def worst_gap(pieces: Sequence[np.ndarray], others: Mapping[str, fcl.CollisionObject]) -> Gap | None:
    """The closest approach of ``pieces`` to any of ``others`` (negative distance: an overlap, at a contact point),
    or None if there are no others."""
    best: Gap | None = None
    objs = [_obj(np.asarray(p)) for p in pieces]
    for name, other in others.items():
        for i, obj in enumerate(objs):
            result = fcl.DistanceResult()
            d = fcl.distance(obj, other, fcl.DistanceRequest(enable_nearest_points=True), result)
            if best is not None and d >= best.distance:
                continue
            if d < 0:
                collision = fcl.CollisionResult()
                fcl.collide(obj, other, fcl.CollisionRequest(num_max_contacts=1, enable_contact=True), collision)
                point = collision.contacts[0].pos if collision.contacts else np.asarray(pieces[i]).mean(axis=0)
            else:
                point = result.nearest_points[0]
            best = Gap(str(name), float(d), i, tuple(float(x) for x in np.asarray(point)))
    return best
