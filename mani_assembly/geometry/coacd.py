"""CoACD for general meshes (a user's own CAD), never with its preprocess/remesh step, always through the gate.

CoACD's remesh preprocessing closes tight holes (measured: it intrudes into a 1 mm clearance), so it is always off
here; the mesh must already be watertight. :func:`coacd_pieces` runs it once and checks the hulls' soundness and
volume; :func:`gated_coacd_pieces` is the FMB-style gate for an assembly: the pieces of a part must not intrude into
any other part at the assembled pose (they keep ``0.8 x gap`` to its exact mesh, or touch within the penetration
tolerance when ``gap`` is 0) and their union must match the part's volume. Where the gate fails, CoACD is run again
with a lower concavity threshold (more, smaller hulls) until it passes; if the finest threshold still fails, the
error names the part, the part it intrudes into and by how much. Results are cached on disk by mesh and settings.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import fcl
import numpy as np
import trimesh

from mani_assembly.geometry.verify import GeometryError, check_pieces

THRESHOLDS = (0.05, 0.02, 0.01, 0.005)
"""CoACD concavity thresholds tried in turn until the gate passes (lower: more hulls, closer to the mesh)."""
GAP_FRACTION = 0.8
"""A piece must keep this fraction of the requested gap to every other part (the FMB asset gate's rule)."""
VOLUME_TOLERANCE = 0.05
CACHE_VERSION = 1
PART_CPU_SECONDS = 60.0
"""CPU seconds the refinement may spend on one part: no finer threshold is started after this (one CoACD run cannot
be interrupted, so a part may overrun by its last run)."""


def coacd_pieces(
    name: str,
    mesh: trimesh.Trimesh,
    threshold: float = 0.02,
    seed: int = 0,
    volume_tolerance: float = VOLUME_TOLERANCE,
    max_convex_hull: int = -1,
    reference_volume: float | None = None,
) -> list[np.ndarray]:
    """Convex hull vertex arrays of a watertight ``mesh`` (its units) from CoACD, checked for soundness and volume
    (against ``reference_volume``, default the mesh's own).

    Raises :class:`GeometryError` naming ``name`` if the mesh is not watertight or the hulls fail the check.
    """
    import coacd

    if not mesh.is_watertight:
        raise GeometryError(f"{name}: mesh is not watertight; CoACD runs without remeshing and needs a closed mesh")
    coacd.set_log_level("error")
    logging.getLogger("coacd").setLevel(logging.ERROR)
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)),
        threshold=threshold,
        max_convex_hull=max_convex_hull,
        preprocess_mode="off",
        seed=seed,
    )
    pieces = [np.asarray(v, dtype=np.float64) for v, _ in parts]
    ref = float(mesh.volume) if reference_volume is None else reference_volume
    check_pieces(name, pieces, ref, volume_tolerance=volume_tolerance)
    return pieces


@dataclass
class GateReport:
    """What the gate measured for one part: how its pieces were made (``method``: "exact" plane splits or "coacd"
    at ``threshold``), pieces, seconds, the worst gap, and why the exact method did not apply (CoACD parts)."""

    part: str
    threshold: float | None
    pieces: int
    seconds: float
    min_gap: float  # smallest distance from a piece to another part's mesh (negative: intrudes)
    volume_error: float
    tries: int
    cached: bool = False
    method: str = "coacd"
    note: str = ""


def _convex_object(points: np.ndarray) -> fcl.CollisionObject:
    hull = trimesh.convex.convex_hull(points)
    faces = np.column_stack([np.full(len(hull.faces), 3), hull.faces]).ravel()
    return fcl.CollisionObject(fcl.Convex(np.asarray(hull.vertices, dtype=np.float64), len(hull.faces), faces))


def piece_gap(pieces: Sequence[np.ndarray], other: fcl.CollisionObject) -> float:
    """Smallest distance from any convex piece to another part (an FCL object, e.g. its exact mesh BVH); -1 if a
    piece overlaps it."""
    request = fcl.DistanceRequest()
    return min(fcl.distance(_convex_object(p), other, request, fcl.DistanceResult()) for p in pieces)


def _cache_key(mesh: trimesh.Trimesh, settings: dict) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(json.dumps(settings, sort_keys=True).encode())
    return h.hexdigest()[:32]


def default_cache_dir() -> Path:
    """``$MANI_ASSEMBLY_CACHE/coacd`` or ``~/.cache/mani-assembly/coacd``."""
    root = os.environ.get("MANI_ASSEMBLY_CACHE") or Path.home() / ".cache" / "mani-assembly"
    return Path(root) / "coacd"


def gated_coacd_pieces(
    name: str,
    mesh: trimesh.Trimesh,
    decompose: trimesh.Trimesh,
    others: Mapping[str, fcl.CollisionObject],
    gap: float,
    reference_volume: float,
    thresholds: Sequence[float] = THRESHOLDS,
    seed: int = 0,
    cache_dir: Path | None = None,
    touch_tolerance: float = 0.0,
    time_limit: float = PART_CPU_SECONDS,
) -> tuple[list[np.ndarray], GateReport]:
    """CoACD pieces of ``decompose`` (``mesh`` itself, or it offset inward by half the clearance) that pass the gate
    against ``others`` (the other parts near it, at the assembled pose, in the same frame).

    ``gap``: the distance every piece must keep to every other part, times :data:`GAP_FRACTION` (0: touching allowed
    within ``touch_tolerance``, the two parts' penetration tolerances). ``reference_volume``: what the union of the
    pieces must fill within :data:`VOLUME_TOLERANCE`. Refines through ``thresholds``; raises :class:`GeometryError`
    naming the part, the part it intrudes into and the depth if none passes, or if ``time_limit`` CPU seconds are
    spent before one does (no finer threshold is started after that). CoACD's output is cached in
    ``cache_dir`` (default :func:`default_cache_dir`) by mesh, threshold and seed; the gate itself always runs.
    """
    cache_dir = default_cache_dir() if cache_dir is None else Path(cache_dir)
    need = GAP_FRACTION * gap if gap > 0 else -touch_tolerance
    t0 = time.process_time()
    failures = []
    for k, threshold in enumerate(thresholds):
        spent = time.process_time() - t0
        if k > 0 and spent > time_limit:
            raise GeometryError(
                f"{name}: CoACD pieces fail the gate ({'; '.join(failures)}); stopped after {spent:.0f} CPU s "
                f"(limit {time_limit:g} s per part) without trying thresholds {list(thresholds[k:])}. {_ADVICE}"
            )
        try:
            pieces, cached = _cached_coacd(name, decompose, threshold, seed, cache_dir)
        except GeometryError as exc:
            failures.append(f"threshold {threshold}: {exc}")
            continue
        volume = check_pieces(name, pieces, reference_volume, volume_tolerance=1.0)["volume_error"]
        probe = shrink_by_tolerance(pieces, touch_tolerance) if gap <= 0 else pieces
        worst, min_gap = _closest(probe, others)
        ok_gap = worst is None or (min_gap > 0 if gap <= 0 else min_gap >= need)
        if ok_gap and volume <= VOLUME_TOLERANCE:
            report = GateReport(name, threshold, len(pieces), time.process_time() - t0, float(min_gap), volume, k + 1)
            report.cached = cached
            return pieces, report
        why = [] if ok_gap else [_intrusion(probe, others, worst, min_gap, need)]
        if volume > VOLUME_TOLERANCE:
            why.append(f"volume {100 * volume:.1f} % off (tolerance {100 * VOLUME_TOLERANCE:.0f} %)")
        failures.append(f"threshold {threshold} ({len(pieces)} pieces): " + " and ".join(why))
    raise GeometryError(f"{name}: CoACD pieces fail the gate at every threshold ({'; '.join(failures)}). {_ADVICE}")


def _cached_coacd(
    name: str, decompose: trimesh.Trimesh, threshold: float, seed: int, cache_dir: Path
) -> tuple[list[np.ndarray], bool]:
    """CoACD's pieces of ``decompose`` at ``threshold`` and ``seed``, and whether they came from ``cache_dir``
    (else they are made now, volume unjudged, and cached there)."""
    settings = {"v": CACHE_VERSION, "threshold": threshold, "seed": seed}
    path = cache_dir / f"{_cache_key(decompose, settings)}.json"
    if path.is_file():
        return [np.asarray(p, dtype=np.float64) for p in json.loads(path.read_text())["pieces"]], True
    pieces = coacd_pieces(name, decompose, threshold, seed, volume_tolerance=1.0)  # volume judged by the gate
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps({"part": name, "settings": settings, "pieces": [p.tolist() for p in pieces]}))
    tmp.replace(path)
    return pieces, False


def _closest(probe: list[np.ndarray], others: Mapping[str, fcl.CollisionObject]) -> tuple[str | None, float]:
    """The other part the pieces come closest to, and their distance to it (None and inf: no others)."""
    gaps = {o: piece_gap(probe, obj) for o, obj in others.items()}
    worst = min(gaps, key=gaps.get) if gaps else None
    return worst, gaps[worst] if worst else np.inf


def _intrusion(
    probe: list[np.ndarray], others: Mapping[str, fcl.CollisionObject], worst: str, min_gap: float, need: float
) -> str:
    """Why the pieces fail the gate's gap: the part they come too close to, where, and how close."""
    from mani_assembly.geometry.clearance import worst_gap

    depth = "overlaps it" if min_gap < 0 else f"keeps only {min_gap * 1e3:.3f} mm"
    place = worst_gap(probe, {worst: others[worst]})
    at = f" at {format_point_mm(place.point)}" if place is not None else ""
    return f"a piece intrudes into {worst!r}{at} ({depth}; needs {max(need, 0) * 1e3:.3f} mm)"


_ADVICE = (
    "Supply exact collision pieces for this part (a group for it alone in collision.json beside the meshes is "
    "enough; the other parts still go to CoACD), or a larger --clearance"
)


def format_point_mm(point: Sequence[float]) -> str:
    """A point of the assembled pose (m) as the place an error names: ``(x, y, z) mm``."""
    return "(" + ", ".join(f"{1e3 * float(c):.2f}" for c in point) + ") mm"


def shrink_by_tolerance(pieces: Sequence[np.ndarray], tolerance: float) -> list[np.ndarray]:
    """Every convex piece with all its faces moved inward by ``tolerance`` (a piece thinner than that is left out: it
    cannot intrude deeper); the pieces themselves if none is left."""
    if tolerance <= 0:
        return list(pieces)
    from scipy.spatial import ConvexHull, HalfspaceIntersection

    out = []
    for p in pieces:
        hull = ConvexHull(p)
        hs = hull.equations.copy()
        hs[:, 3] += tolerance
        interior = p[hull.vertices].mean(axis=0)
        if np.any(hs[:, :3] @ interior + hs[:, 3] >= 0):
            continue  # thinner than the tolerance: cannot intrude deeper than it
        out.append(np.asarray(HalfspaceIntersection(hs, interior).intersections))
    return out or list(pieces)
