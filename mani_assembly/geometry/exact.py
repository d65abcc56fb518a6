"""Exact convex decomposition of polyhedral solids (a user's CAD: boxes, bores, slots, bosses) by plane splits.

A closed polyhedron with no reflex (concave) edge is convex. Cutting a solid by the plane of a face next to one of
its reflex edges removes that edge and makes no new one: every new edge lies where the plane meets the solid, where
the solid on the kept side is locally the intersection of two half-spaces. So splitting recursively by such planes
(manifold3d's ``split_by_plane``) ends in convex cells whose union is the solid itself; adjacent cells whose union is
still convex are then merged. Nothing is approximated: each piece's hull is the piece, and the pieces fill the solid's
volume to rounding.

Each cut takes the plane that removes the most of the cell's reflex edges (a blind hole's floor removes its whole
rim at once), ties broken by the plane through the cell's middle. A polygonised bore of ``n`` segments has ``n``
reflex edges and costs about ``n / 2`` pieces; an organic mesh (thousands of slightly concave edges) would cost
thousands, so the method stops at ``max_pieces`` (or ``max_planes`` distinct cutting planes) with
:class:`ExactDecompositionError`, and the caller falls back to CoACD.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import fcl
import numpy as np
import trimesh
from manifold3d import Manifold, ManifoldError, Mesh64

from mani_assembly.geometry.errors import GeometryError
from mani_assembly.geometry.pieces import pieces_to_manifold
from mani_assembly.geometry.verify import piece_width

if TYPE_CHECKING:
    from mani_assembly.geometry.clearance import ClearanceReport, Gap
    from mani_assembly.geometry.coacd import GateReport

MAX_PIECES = 512
"""Cells (pieces and the slivers that are dropped) one part may need before the exact method gives up: a convex piece
touches one facet of a bore, so about sixteen 32-segment bores, or four 128-segment ones."""
MAX_PLANES = 1024
"""Distinct planes next to reflex edges a part may have before the exact method is not tried at all."""
REFLEX_ANGLE_RAD = 1e-3
"""Edges bent inward by less than this count as flat (float32 STL rounding, cut faces)."""
REL_PRECISION = 1e-6
"""What manifold3d treats as coplanar or degenerate, relative to the solid's size (0.1 um for a 100 mm part): CAD
exported as float32 STL in a rotated frame has faces coplanar only to about 3e-8 of its size."""
CONVEX_DEPTH = 1e-6
"""A cell is convex when its hull adds no more volume than its surface area times this fraction of the solid's size
(0.1 um for a 100 mm part, a thousandth of the 0.1 mm that matters in contact)."""


SLIVER_VOLUME = 1e-6
"""A cell smaller than this fraction of the solid that no plane cuts any further (two cuts meeting at a bore's
vertex to rounding's distance leave one) is dropped."""
VOLUME_TOLERANCE = 1e-4
"""The pieces must fill the solid to this fraction: what dropped slivers held (0.006 % for a 128-segment bore pair in
a float32 STL) and rounding."""


class ExactDecompositionError(GeometryError):
    """The exact method does not apply to this solid (too many pieces or planes, or a cut that does not cut)."""


@dataclass
class ExactReport:
    """What the exact decomposition of one solid measured."""

    pieces: int
    reflex_edges: int
    planes: int
    splits: int
    merges: int
    slivers: int  # cells dropped: thinner than the minimum width, or too small to cut further
    volume_error: float  # |union of the pieces' hulls - solid| / solid
    hull_depth: float  # the largest (hull volume - piece volume) / piece area over the pieces (length units)
    seconds: float


def to_manifold64(vertices: np.ndarray, faces: np.ndarray) -> Manifold:
    """A manifold3d solid from a closed triangle mesh, in double precision."""
    return Manifold(
        Mesh64(np.ascontiguousarray(vertices, dtype=np.float64), np.ascontiguousarray(faces, dtype=np.uint32))
    )


def _mesh_of(solid: Manifold) -> trimesh.Trimesh:
    m = solid.to_mesh64()
    return trimesh.Trimesh(np.asarray(m.vert_properties)[:, :3], np.asarray(m.tri_verts, dtype=np.int64))


def reflex_planes(mesh: trimesh.Trimesh, angle: float = REFLEX_ANGLE_RAD) -> tuple[np.ndarray, np.ndarray]:
    """The reflex edges of a welded closed mesh as ``(E, 2)`` face pairs, and the planes of the faces next to them
    as ``(E, 2, 4)`` rows ``(n, d)`` with ``n . x = d`` and ``n`` the outward unit normal."""
    adj = np.asarray(mesh.face_adjacency)
    if len(adj) == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros((0, 2, 4))
    reflex = ~np.asarray(mesh.face_adjacency_convex) & (np.asarray(mesh.face_adjacency_angles) > angle)
    pairs = adj[reflex]
    normals = np.asarray(mesh.face_normals)
    origins = np.asarray(mesh.triangles)[:, 0, :]
    n = normals[pairs]  # (E, 2, 3)
    d = np.einsum("ekj,ekj->ek", n, origins[pairs])
    return pairs, np.concatenate([n, d[..., None]], axis=2)


def _reflex_edges(mesh: trimesh.Trimesh, angle: float) -> np.ndarray:
    """The reflex edges of a welded closed mesh as ``(E, 2)`` vertex pairs, in the order of :func:`reflex_planes`."""
    if len(mesh.face_adjacency) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    reflex = ~np.asarray(mesh.face_adjacency_convex) & (np.asarray(mesh.face_adjacency_angles) > angle)
    return np.asarray(mesh.face_adjacency_edges)[reflex]


def _plane_keys(planes: np.ndarray, scale: float) -> list[tuple]:
    """Keys that equal for the same plane (normal to 1e-6, offset to 1e-6 of the solid's size)."""
    q = np.round(planes[:, :3] * 1e6).astype(np.int64)
    o = np.round(planes[:, 3] / (scale * 1e-6)).astype(np.int64)
    return [(*a, b) for a, b in zip(q.tolist(), o.tolist(), strict=True)]


def _hull_depth(solid: Manifold) -> float:
    """The volume the hull adds over ``solid``, per unit of its surface area (a mean depth, length units)."""
    area = solid.surface_area()
    return (solid.hull().volume() - solid.volume()) / area if area > 0 else 0.0


def _choose_cut(cell: Manifold, scale: float, angle: float, tried: set) -> tuple[np.ndarray, float] | None:
    """The plane (normal, offset) removing most of ``cell``'s reflex edges (then: cutting through fewest of the others,
    then: passing nearest its middle), or None if it has none left."""
    mesh = _mesh_of(cell)
    pairs, planes = reflex_planes(mesh, angle)
    if len(pairs) == 0:
        return None
    flat = planes.reshape(-1, 4)
    keys = _plane_keys(flat, scale)
    edge_of = np.repeat(np.arange(len(pairs)), 2)
    removes: dict[tuple, set] = {}
    plane_of: dict[tuple, np.ndarray] = {}
    for k, key, row in zip(edge_of.tolist(), keys, flat, strict=True):
        removes.setdefault(key, set()).add(k)
        plane_of.setdefault(key, row)
    centre = np.asarray(mesh.vertices).mean(axis=0)
    ends = np.asarray(mesh.vertices)[_reflex_edges(mesh, angle)]  # (E, 2, 3)
    tol = 1e-6 * scale

    def crossings(row: np.ndarray) -> int:  # reflex edges the plane would cut through (more pieces, slivers)
        side = ends @ row[:3] - row[3]
        return int(np.sum((side.min(axis=1) < -tol) & (side.max(axis=1) > tol)))

    ranked = sorted(
        (key for key in removes if key not in tried),
        key=lambda key: (
            -len(removes[key]),
            crossings(plane_of[key]),
            abs(float(plane_of[key][:3] @ centre - plane_of[key][3])),
        ),
    )
    if not ranked:
        return None
    key = ranked[0]
    tried.add(key)
    return plane_of[key][:3], float(plane_of[key][3])


def _merge(cells: list[Manifold], depth: float) -> tuple[list[Manifold], int]:
    """Greedily merge pairs of cells whose union is convex (its hull adds no volume)."""
    cells = list(cells)
    volumes = [c.volume() for c in cells]
    boxes = [np.asarray(c.bounding_box()) for c in cells]
    merges = 0
    i = 0
    while i < len(cells):
        j = i + 1
        merged = False
        while j < len(cells):
            lo_i, hi_i, lo_j, hi_j = boxes[i][:3], boxes[i][3:], boxes[j][:3], boxes[j][3:]
            slack = 1e-9 * float(np.max(hi_i - lo_i) + np.max(hi_j - lo_j))
            if np.all(lo_i <= hi_j + slack) and np.all(lo_j <= hi_i + slack):
                union = Manifold.batch_hull([cells[i], cells[j]])
                total = volumes[i] + volumes[j]
                if union.volume() - total <= depth * union.surface_area():
                    cells[i], volumes[i], boxes[i] = union, union.volume(), np.asarray(union.bounding_box())
                    del cells[j], volumes[j], boxes[j]
                    merges += 1
                    merged = True
                    continue
            j += 1
        if not merged:
            i += 1
    return cells, merges


def _read_solid(vertices: np.ndarray, faces: np.ndarray, name: str) -> tuple[trimesh.Trimesh, Manifold, float]:
    """The mesh, its manifold3d solid and the solid's size (its bounding box diagonal); raises
    :class:`ExactDecompositionError` when manifold3d cannot read it as a closed solid."""
    mesh = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64))
    try:
        solid = to_manifold64(mesh.vertices, mesh.faces).with_precision(REL_PRECISION)
        status = str(solid.status()) if solid.is_empty() or solid.volume() <= 0 else None
    except ManifoldError as exc:
        status = str(exc)
    if status is not None:
        raise ExactDecompositionError(f"{name}: the mesh is not a closed solid manifold3d can read ({status})")
    lo, hi = (np.asarray(b) for b in np.split(np.asarray(solid.bounding_box()), 2))
    return mesh, solid, float(np.linalg.norm(hi - lo))


def _convex_cells(
    solid: Manifold, scale: float, angle: float, name: str, max_pieces: int, too_many: str
) -> tuple[list[Manifold], int, int]:
    """Split ``solid`` by the planes of its reflex edges until every cell is convex: the cells, the splits made and
    the slivers dropped (cells below :data:`SLIVER_VOLUME` that no plane cuts). ``too_many`` says what the part has,
    for the error past ``max_pieces``."""
    total = solid.volume()
    tiny = 1e-9 * total
    todo: list[tuple[Manifold, set]] = [(c, set()) for c in solid.decompose()]
    done: list[Manifold] = []
    splits = slivers = 0
    while todo:
        cell, tried = todo.pop()
        if len(done) + len(todo) >= max_pieces:
            raise ExactDecompositionError(f"{name}: more than {max_pieces} exact convex pieces ({too_many})")
        while True:
            cut = _choose_cut(cell, scale, angle, tried)
            if cut is None:
                break
            above, below = cell.split_by_plane(cut[0], cut[1])
            if above.volume() > tiny and below.volume() > tiny:
                break
        if cut is None:
            excess = _hull_depth(cell)
            if excess > CONVEX_DEPTH * scale and cell.volume() < SLIVER_VOLUME * total:
                slivers += 1  # a sliver between cuts that meet at rounding's distance: nothing cuts it further
                continue
            if excess > CONVEX_DEPTH * scale:
                raise ExactDecompositionError(
                    f"{name}: a cell near {np.round(_mesh_of(cell).vertices.mean(axis=0), 6).tolist()} keeps reflex "
                    f"edges that no face plane cuts (its hull adds {excess:.3g} per unit area)"
                )
            done.append(cell)
            continue
        splits += 1
        for side in (above, below):
            for c in side.decompose():
                if c.volume() > tiny:
                    todo.append((c, set(tried)))
    return done, splits, slivers


def exact_pieces(
    vertices: np.ndarray,
    faces: np.ndarray,
    name: str = "part",
    max_pieces: int = MAX_PIECES,
    max_planes: int = MAX_PLANES,
    angle: float = REFLEX_ANGLE_RAD,
    min_width: float = 1e-5,
) -> tuple[list[np.ndarray], ExactReport]:
    """Exact convex pieces (hull vertex arrays, the mesh's units) of a closed polyhedral mesh, and what it cost.

    Raises :class:`ExactDecompositionError` naming ``name`` when the solid has more than ``max_planes`` distinct
    planes next to reflex edges, when the pieces would exceed ``max_pieces``, or when a cell keeps a reflex edge no
    plane can cut; the union of the pieces is checked against the solid's volume (:data:`VOLUME_TOLERANCE`) and
    every piece against its hull (:data:`CONVEX_DEPTH`). Pieces thinner than ``min_width`` (slivers between a cut and
    a face that is coplanar with it only to rounding) and cells below :data:`SLIVER_VOLUME` that no plane cuts are
    dropped; the volume check counts what they held.
    """
    t0 = time.process_time()
    mesh, solid, scale = _read_solid(vertices, faces, name)
    pairs, planes = reflex_planes(mesh, angle)
    distinct = len(set(_plane_keys(planes.reshape(-1, 4), scale))) if len(pairs) else 0
    if distinct > max_planes:
        raise ExactDecompositionError(
            f"{name}: {len(pairs)} reflex edges on {distinct} distinct planes (more than {max_planes}): not a "
            f"polyhedral CAD part"
        )
    too_many = f"{len(pairs)} reflex edges on {distinct} planes"
    done, splits, slivers = _convex_cells(solid, scale, angle, name, max_pieces, too_many)
    cells, merges = _merge(done, CONVEX_DEPTH * scale)
    pieces = [np.unique(np.asarray(c.to_mesh64().vert_properties)[:, :3], axis=0) for c in cells]
    keep = [k for k, p in enumerate(pieces) if piece_width(p) >= min_width]  # slivers from rounding
    slivers += len(pieces) - len(keep)
    pieces, cells = [pieces[k] for k in keep], [cells[k] for k in keep]
    total = solid.volume()
    volume_error = abs(pieces_to_manifold(pieces).volume() - total) / total
    excess = max(_hull_depth(c) for c in cells)
    if volume_error > VOLUME_TOLERANCE:
        raise ExactDecompositionError(
            f"{name}: the {len(pieces)} exact pieces fill {100 * volume_error:.4f} % more or less than the solid"
        )
    report = ExactReport(
        pieces=len(pieces),
        reflex_edges=len(pairs),
        planes=distinct,
        splits=splits,
        merges=merges,
        slivers=slivers,
        volume_error=float(volume_error),
        hull_depth=float(excess),
        seconds=time.process_time() - t0,
    )
    return pieces, report


def gated_exact_pieces(
    name: str,
    vertices: np.ndarray,
    faces: np.ndarray,
    others: Mapping[str, trimesh.Trimesh],
    gap: float,
    reference_volume: float,
    lowest_volume: float,
    touch_tolerance: float = 0.0,
    touching_others: Mapping[str, fcl.CollisionObject] | None = None,
    max_pieces: int = MAX_PIECES,
    volume_tolerance: float = 0.02,
) -> tuple[list[np.ndarray], GateReport]:
    """Exact pieces of a part (:func:`exact_pieces`) with the clearance made where it meets the others, through the
    gate; metres, the assembled pose.

    ``others``: the other parts near it, their exact meshes.
    ``gap`` > 0: the faces another part lies in front of move inward by ``gap``
    (:func:`mani_assembly.geometry.clearance.contact_clearance`; half the clearance, so two parts treated alike keep
    the whole of it), then every piece must keep :data:`~mani_assembly.geometry.coacd.GAP_FRACTION` x ``gap`` to
    every other part. ``gap`` = 0: touching is allowed; the pieces shrunk by ``touch_tolerance`` must not meet
    ``touching_others`` (the others' meshes offset inward by their tolerances). The union of the pieces must fill
    ``lowest_volume`` to ``reference_volume`` within ``volume_tolerance``. Raises
    :class:`ExactDecompositionError` where the exact method does not apply (the caller falls back to CoACD), and
    :class:`GeometryError` naming the part, the neighbour, the place (mm) and the option to change where the pieces
    fail the gate.
    """
    from mani_assembly.geometry.clearance import contact_clearance
    from mani_assembly.geometry.coacd import GateReport
    from mani_assembly.geometry.mesh_bvh import bvh_model

    t0 = time.process_time()
    pieces, report = exact_pieces(vertices, faces, name, max_pieces)
    exact_objects = {n: fcl.CollisionObject(bvh_model(m.vertices, m.faces)) for n, m in others.items()}
    done, against = None, touching_others or exact_objects
    if gap > 0:
        pieces, done = contact_clearance(pieces, others, gap, touch_tolerance)
        against = exact_objects
    worst = _gated_gap(name, pieces, gap, touch_tolerance, against)
    volume_error = _gated_volume(name, pieces, reference_volume, lowest_volume, volume_tolerance, done, gap)
    gate = GateReport(
        name,
        None,
        len(pieces),
        time.process_time() - t0,
        float(worst.distance) if worst is not None else float("inf"),
        volume_error,
        1,
        method="exact",
        note=_exact_note(report, done, gap),
    )
    return pieces, gate


def _gated_gap(
    name: str, pieces: list[np.ndarray], gap: float, touch_tolerance: float, others: Mapping[str, fcl.CollisionObject]
) -> Gap | None:
    """The pieces' closest approach to ``others``; raises :class:`GeometryError` naming the piece, the neighbour and
    the place where it is under :data:`~mani_assembly.geometry.coacd.GAP_FRACTION` x ``gap`` (``gap`` > 0), or
    where the pieces shrunk by ``touch_tolerance`` meet it (``gap`` = 0)."""
    from mani_assembly.geometry.clearance import worst_gap
    from mani_assembly.geometry.coacd import GAP_FRACTION, format_point_mm, shrink_by_tolerance

    if gap > 0:
        need = GAP_FRACTION * gap
        worst = worst_gap(pieces, others)
        ok = worst is None or worst.distance >= need
    else:
        need = 0.0
        worst = worst_gap(shrink_by_tolerance(pieces, touch_tolerance), others)
        ok = worst is None or worst.distance > 0
    if not ok:
        depth = "overlaps it" if worst.distance < 0 else f"keeps only {worst.distance * 1e3:.3f} mm"
        raise GeometryError(
            f"{name}: exact pieces ({len(pieces)}) fail the gate: piece {worst.piece} meets {worst.neighbour!r} at "
            f"{format_point_mm(worst.point)} in the assembled pose ({depth}; needs {need * 1e3:.3f} mm). "
            + (_THINNER_THAN_CLEARANCE if gap > 0 else _OVERLAP_IN_CAD)
        )
    return worst


def _gated_volume(
    name: str,
    pieces: list[np.ndarray],
    reference_volume: float,
    lowest_volume: float,
    volume_tolerance: float,
    done: ClearanceReport | None,
    gap: float,
) -> float:
    """The pieces' volume error (:func:`~mani_assembly.geometry.verify.check_pieces`); where they do not fill the
    part, the error names what the clearance (``done``) dropped, if it dropped a piece."""
    from mani_assembly.geometry.coacd import format_point_mm
    from mani_assembly.geometry.verify import check_pieces

    try:
        numbers = check_pieces(
            name, pieces, reference_volume, volume_tolerance=volume_tolerance, lowest_volume=lowest_volume
        )
    except GeometryError as exc:
        drop = done.largest_drop if done is not None else None
        if drop is None:
            raise
        raise GeometryError(
            f"{exc}: {done.dropped} pieces ({done.dropped_volume / reference_volume:.1%} of the part) were thinner "
            f"than the {gap * 1e3:g} mm they must give up where they meet the others, the largest where it meets "
            f"{drop.neighbour!r} at {format_point_mm(drop.point)} in the assembled pose. Plan with a smaller "
            f"--clearance, or thicken the part there"
        ) from exc
    return float(numbers["volume_error"])


_THINNER_THAN_CLEARANCE = (
    "The part is thinner there than the clearance it must give up: plan with a smaller --clearance, or supply exact "
    "collision pieces for this part (a group for it in collision.json beside the meshes)"
)
_OVERLAP_IN_CAD = "The parts overlap there in the CAD: fix the model, or plan with --clearance > 0"


def _exact_note(report: ExactReport, done, gap: float) -> str:
    """The gate report's note on exact pieces: the decomposition's counts, and what the clearance (``done``, the
    :func:`~mani_assembly.geometry.clearance.contact_clearance` report, or None) did."""
    note = (
        f"{report.pieces} convex cells from {report.splits} plane splits of {report.reflex_edges} reflex edges "
        f"({report.merges} merged, {report.slivers} slivers dropped, volume {report.volume_error:.1e} off the solid)"
    )
    if done is not None:
        note += (
            f"; {done.faces_moved} faces in contact moved in by {gap * 1e3:g} mm, {done.clips} edge contacts cut, "
            f"{done.dropped} slivers dropped"
        )
    return note
