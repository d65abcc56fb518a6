"""The planner's input: a folder of part meshes in the assembled pose, read, unit-converted and validated.

Collision pieces come from a ``collision.json`` beside the meshes (or one folder up, as in ``assets/<assembly>/``)
for every part it has a group for (when the group matches its mesh's volume); the other parts are decomposed here:
exactly, by plane splits at their reflex edges (:mod:`mani_assembly.geometry.exact`), with the clearance made where
they meet the other parts (:mod:`mani_assembly.geometry.clearance`), and by CoACD (no remesh) only where the exact
method does not apply (an organic mesh, more pieces than ``max_pieces``). Every part's pieces go through the gate.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import fcl
import numpy as np
import trimesh
from manifold3d import Manifold, Mesh

from mani_assembly.geometry import GeometryError, check_pieces, load_pieces
from mani_assembly.geometry.mesh_bvh import penetration_tolerance

UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "in": 0.0254, "ft": 0.3048}
MESH_SUFFIXES = (".obj", ".stl", ".ply")
OVERLAP_TOLERANCE_M3 = 1e-10
DENSITY_KG_M3 = 1200.0
"""Part density for the stability simulation (printed plastic)."""


class PlanInputError(ValueError):
    """Bad planner input; the message names the file or part and the reason."""


@dataclass
class PartGeom:
    """One part in the assembled pose (metres): mesh, convex collision pieces, and where they came from."""

    name: str
    mesh: trimesh.Trimesh
    pieces: list[np.ndarray]
    mesh_file: Path
    pieces_source: str
    posed: bool = False  # placed by a poses file (the mesh file is part-local)
    _welded: tuple | None = field(default=None, repr=False, compare=False)

    @property
    def vertices(self) -> np.ndarray:
        return np.concatenate(self.pieces)

    def welded(self) -> tuple[np.ndarray, np.ndarray]:
        """``(vertices, faces)`` of the mesh with duplicate vertices merged (what the exact BVH checks use)."""
        if self._welded is None:
            m = trimesh.Trimesh(np.asarray(self.mesh.vertices), np.asarray(self.mesh.faces), process=False)
            m.merge_vertices()
            self._welded = (np.asarray(m.vertices), np.asarray(m.faces))
        return self._welded

    def tolerance(self) -> float:
        """Penetration treated as touching for this part (m), from its size (:func:`penetration_tolerance`)."""
        return penetration_tolerance(self.welded()[0])


def unit_scale(units: str) -> float:
    if units not in UNITS:
        raise PlanInputError(f"unknown units {units!r}; use one of: {', '.join(UNITS)}")
    return UNITS[units]


def read_mesh(path: Path, scale: float, part: str | None = None, repair: bool = False) -> trimesh.Trimesh:
    """Read one mesh (OBJ/STL/PLY) without merging vertices, scaled to metres; must be non-empty and watertight.

    A mesh with open edges is refused, naming the file, the part and the number of open edges; with ``repair``,
    trimesh's repair (merge vertices, fix winding and normals, fill holes) is tried first and the mesh refused only
    if it is still open."""
    who = f"{path} (part {part or path.stem!r})"
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on bad files
        raise PlanInputError(f"{who}: cannot be read as a mesh ({type(exc).__name__}: {exc})") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise PlanInputError(f"{who}: the mesh is empty (no faces)")
    if not mesh.is_watertight:
        merged = mesh.copy()
        merged.merge_vertices()
        if not merged.is_watertight and repair:
            trimesh.repair.fix_winding(merged)
            trimesh.repair.fix_normals(merged)
            trimesh.repair.fill_holes(merged)
        if not merged.is_watertight:
            open_edges = int(len(trimesh.grouping.group_rows(merged.edges_sorted, require_count=1)))
            hint = (
                "trimesh's repair (--repair) could not close it; close it in your CAD"
                if repair
                else "re-export it closed, or run with --repair to let trimesh fill the holes"
            )
            raise PlanInputError(f"{who}: the mesh is not watertight ({open_edges} open edges); {hint}")
        mesh = merged
    mesh = trimesh.Trimesh(np.asarray(mesh.vertices) * scale, np.asarray(mesh.faces), process=False)
    if mesh.volume <= 0:
        raise PlanInputError(f"{who}: the mesh has no volume ({mesh.volume:.3g} m^3); are its faces inside out?")
    return mesh


PLAUSIBLE_SIZE_M = (0.002, 1.0)
"""A part's largest extent a two-Panda workcell can handle; outside it, the units are probably wrong."""


def units_warning(name: str, extent_m: float, units: str) -> str | None:
    """A warning when a part's largest extent (m, as read with ``units``) is implausible and another unit would make
    it plausible (a mm model read as metres is 1000 x too big), else None."""
    lo, hi = PLAUSIBLE_SIZE_M
    if lo <= extent_m <= hi:
        return None
    raw = extent_m / UNITS[units]
    fits = [u for u in ("mm", "cm", "m", "in") if u != units and lo <= raw * UNITS[u] <= hi]
    if not fits:
        return None
    return (
        f"part {name!r} is {extent_m:.4g} m across with --units {units}; with --units {fits[0]} it would be "
        f"{raw * UNITS[fits[0]]:.4g} m: check the units"
    )


def read_poses(path: Path, names: list[str], scale: float) -> dict[str, np.ndarray]:
    """A poses file: JSON ``{part: 4x4}`` or ``{part: {"xyz": [x, y, z], "quat": [qw, qx, qy, qz]}}`` (optionally
    under a top-level ``"parts"`` key), translations in the meshes' units; returns part -> 4x4 in metres (part-local
    mesh frame -> assembled pose). Every part must have a pose; errors name the file and the part."""
    from mani_assembly.plans import pose_to_matrix

    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise PlanInputError(f"{path}: cannot read the poses file ({exc})") from exc
    doc = doc.get("parts", doc) if isinstance(doc, dict) else doc
    if not isinstance(doc, dict):
        raise PlanInputError(f"{path}: expected an object mapping part names to poses")
    missing = [n for n in names if n not in doc]
    extra = [n for n in doc if n not in names]
    if missing or extra:
        raise PlanInputError(f"{path}: poses for {extra or 'no unknown parts'} without meshes; missing for {missing}")
    out = {}
    for n in names:
        v = doc[n]
        try:
            if isinstance(v, dict):
                xyz, quat = np.asarray(v["xyz"], dtype=np.float64), np.asarray(v["quat"], dtype=np.float64)
                if xyz.shape != (3,) or quat.shape != (4,) or np.linalg.norm(quat) < 1e-9:
                    raise ValueError("xyz must be 3 numbers and quat 4 (qw, qx, qy, qz), not all zero")
                m = pose_to_matrix([*xyz, *quat])
            else:
                m = np.asarray(v, dtype=np.float64)
                if m.shape != (4, 4):
                    raise ValueError(f"a 4x4 matrix expected, got shape {m.shape}")
                if not np.allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-6) or np.linalg.det(m[:3, :3]) < 0:
                    raise ValueError("the rotation is not orthonormal and right-handed")
        except (KeyError, TypeError, ValueError) as exc:
            raise PlanInputError(f"{path}: part {n!r}: bad pose ({exc})") from exc
        m = m.copy()
        m[:3, 3] *= scale
        out[n] = m
    return out


def to_manifold(mesh: trimesh.Trimesh) -> Manifold:
    return Manifold(Mesh(np.asarray(mesh.vertices, dtype=np.float32), np.asarray(mesh.faces, dtype=np.uint32)))


def check_overlaps(parts: list[PartGeom]) -> int:
    """Raise if two parts overlap in the assembled pose (which pair, the overlap's volume and depth); returns the pairs
    checked. Touching is not overlapping: an intersection no deeper than the two parts' penetration tolerances
    (:mod:`mani_assembly.geometry.mesh_bvh`; tessellation of mating curved faces) is accepted."""
    solids = [to_manifold(p.mesh) for p in parts]
    checked = 0
    for i, a in enumerate(parts):
        for j in range(i + 1, len(parts)):
            b = parts[j]
            lo_a, hi_a = a.mesh.bounds
            lo_b, hi_b = b.mesh.bounds
            checked += 1
            if np.any(hi_a < lo_b) or np.any(hi_b < lo_a):
                continue
            inter = solids[i] ^ solids[j]
            vol = inter.volume()
            if vol > OVERLAP_TOLERANCE_M3:
                box = np.asarray(inter.bounding_box())
                depth = float((box[3:] - box[:3]).min())
                if depth <= a.tolerance() + b.tolerance():
                    continue
                raise PlanInputError(
                    f"parts {a.name!r} ({a.mesh_file.name}) and {b.name!r} ({b.mesh_file.name}) overlap in the "
                    f"assembled pose: {vol * 1e9:.3f} mm^3, {depth * 1e3:.3f} mm deep"
                )
    return checked


def _collision_file(folder: Path, names: list[str]) -> Path | None:
    """The ``collision.json`` beside the meshes (else one folder up) that has a group for at least one part."""
    for candidate in (folder / "collision.json", folder.parent / "collision.json"):
        if candidate.is_file():
            groups, _ = load_pieces(candidate)
            if any(n in groups for n in names):
                return candidate
    return None


class PlanInputWarning(UserWarning):
    """Planner input that is probably wrong but can be planned (units that look off by a factor)."""


def shrink_pieces(
    name: str, pieces: list[np.ndarray], offset: float, mesh: trimesh.Trimesh | None = None
) -> list[np.ndarray]:
    """Every convex piece with its faces moved inward by ``offset`` (m): the physics keeps 2 x offset between parts
    that touch in the CAD. With the part's ``mesh``, only the faces on its surface move (a face between two pieces
    stays), so the thin pieces of an exact decomposition around a tessellated hole keep their volume; without it,
    every face moves. A piece too thin for that is shrunk by half as much, and so on, so that it keeps a volume."""
    from scipy.spatial import HalfspaceIntersection

    from mani_assembly.geometry.collide import convex_hull, shrink_convex

    out = []
    for p in pieces:
        moved = None
        if mesh is not None:
            verts, _, eq = convex_hull(p)
            # a face is on the surface if a point just outside its centre is outside the part
            centres = np.array([verts[np.abs(verts @ e[:3] + e[3]) < 1e-9].mean(axis=0) for e in eq])
            outside = ~mesh.contains(centres + 1e-6 * eq[:, :3])
            moved = eq.copy()
            moved[outside, 3] += offset
        d = offset
        while True:
            try:
                if moved is None:
                    out.append(shrink_convex(p, d))
                else:
                    interior = verts.mean(axis=0)
                    if np.any(moved[:, :3] @ interior + moved[:, 3] >= 0):
                        raise ValueError("thinner than the offset")
                    out.append(np.asarray(HalfspaceIntersection(moved, interior).intersections))
                break
            except (ValueError, RuntimeError):  # scipy's QhullError is a RuntimeError
                d /= 2
                if moved is not None:
                    moved[outside, 3] -= d
                if d < 1e-7:
                    out.append(np.asarray(p))
                    break
    return out


def neighbours(part: PartGeom, parts: list[PartGeom], margin: float) -> list[PartGeom]:
    """The other parts whose bounding boxes come within ``margin`` (m) of this one's."""
    lo, hi = part.mesh.bounds
    return [
        o
        for o in parts
        if o is not part and not (np.any(o.mesh.bounds[0] > hi + margin) or np.any(o.mesh.bounds[1] < lo - margin))
    ]


def load_parts(
    folder: str | Path,
    units: str = "m",
    poses: str | Path | None = None,
    repair: bool = False,
    clearance: float | None = None,
    cache_dir: Path | None = None,
    report: list | None = None,
    coacd_seconds: float | None = None,
    max_pieces: int | None = None,
) -> list[PartGeom]:
    """Read and validate every mesh in ``folder`` (sorted by name); raises :class:`PlanInputError` on bad input.

    ``poses``: a poses file (:func:`read_poses`) placing part-local meshes (default: ``poses.json`` in the folder, if
    there). Collision pieces: the exact ones of a ``collision.json`` beside the meshes (or one folder up) for the parts
    it has a matching group for; for the others an exact convex decomposition by plane splits, with the clearance
    made where the part meets the others (:func:`exact_part_pieces`, at most ``max_pieces`` pieces, default
    :data:`mani_assembly.geometry.exact.MAX_PIECES`), and where that does not apply (an organic mesh, more pieces
    than that) CoACD through the gate (:func:`gated_coacd_pieces`), each part given ``coacd_seconds`` CPU seconds
    (default :data:`mani_assembly.geometry.coacd.PART_CPU_SECONDS`).
    ``clearance`` (m, per side): the gap the physics pieces keep at every mating pair; default
    :data:`DEFAULT_CLEARANCE_M` when any part is decomposed here and 0 when the collision.json has every part (its
    clearance is designed in). ``report`` collects the gate's numbers per part.
    """
    from mani_assembly.cad import DEFAULT_CLEARANCE_M
    from mani_assembly.geometry.exact import MAX_PIECES, ExactDecompositionError

    folder = Path(folder)
    files, meshes, placed = _read_meshes(folder, units, poses, repair)
    parts, pending = _supplied_pieces(folder, files, meshes, placed)
    check_overlaps(parts)
    max_pieces = MAX_PIECES if max_pieces is None else int(max_pieces)
    gap = float(DEFAULT_CLEARANCE_M if clearance is None and pending else (clearance or 0.0))
    for part in parts:
        if part.pieces_source != "coacd" and gap > 0:
            part.pieces = shrink_pieces(part.name, part.pieces, gap / 2, part.mesh)
            part.pieces_source += f"+clearance {gap * 1e3:g} mm"
    for part in pending:
        near = neighbours(part, parts, max(gap, 1e-3))
        try:
            exact_gate = exact_part_pieces(part, near, gap, max_pieces)
        except ExactDecompositionError as exc:
            exact_gate, why_not = None, str(exc)
        except GeometryError as exc:
            raise PlanInputError(str(exc)) from exc
        if exact_gate is not None:
            part.pieces, gate = exact_gate
            part.pieces_source = "exact" + (f"+clearance {gap * 1e3:g} mm" if gap > 0 else "")
        else:
            part.pieces, gate = _coacd_part_pieces(part, near, gap, why_not, cache_dir, coacd_seconds)
            part.pieces_source = "coacd" + (f"+clearance {gap * 1e3:g} mm" if gap > 0 else "")
        if report is not None:
            report.append(gate)
    return parts


def _read_meshes(
    folder: Path, units: str, poses: str | Path | None, repair: bool
) -> tuple[list[Path], dict[str, trimesh.Trimesh], dict[str, np.ndarray]]:
    """The folder's mesh files (sorted), each part's mesh in metres, assembled (placed by the poses file, when there
    is one), and the poses that placed them; a warning when the units look wrong."""
    scale = unit_scale(units)
    if not folder.is_dir():
        raise PlanInputError(f"{folder}: not a folder of part meshes")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in MESH_SUFFIXES)
    if not files:
        raise PlanInputError(f"{folder}: the folder has no part meshes ({', '.join(MESH_SUFFIXES)}): nothing to plan")
    if len(files) < 2:
        raise PlanInputError(f"{folder}: needs at least 2 part meshes ({', '.join(MESH_SUFFIXES)}), found {len(files)}")
    names = [f.stem for f in files]
    if len(set(names)) != len(names):
        raise PlanInputError(f"{folder}: two meshes share a name: {sorted(names)}")
    meshes = {f.stem: read_mesh(f, scale, f.stem, repair) for f in files}
    if poses is None and (folder / "poses.json").is_file():
        poses = folder / "poses.json"
    placed = read_poses(Path(poses), names, scale) if poses is not None else {}
    for n, m in placed.items():
        meshes[n] = trimesh.Trimesh(
            np.asarray(meshes[n].vertices) @ m[:3, :3].T + m[:3, 3], np.asarray(meshes[n].faces), process=False
        )
    largest = max(meshes, key=lambda n: float(meshes[n].extents.max()))
    message = units_warning(largest, float(meshes[largest].extents.max()), units)
    if message:
        warnings.warn(message, PlanInputWarning, stacklevel=3)
    return files, meshes, placed


def _supplied_pieces(
    folder: Path, files: list[Path], meshes: dict[str, trimesh.Trimesh], placed: dict[str, np.ndarray]
) -> tuple[list[PartGeom], list[PartGeom]]:
    """Every part, with the pieces of a ``collision.json`` beside the meshes where it has a group that fits the mesh;
    and the parts still to decompose (pieces ``[]``, source ``coacd`` until they are made)."""
    names = [f.stem for f in files]
    collision = _collision_file(folder, names)
    groups = load_pieces(collision)[0] if collision else {}
    parts: list[PartGeom] = []
    pending = []
    for f in files:
        mesh = meshes[f.stem]
        if f.stem in groups:
            pieces = groups[f.stem]
            if f.stem in placed:
                t = placed[f.stem]
                pieces = [q @ t[:3, :3].T + t[:3, 3] for q in pieces]
            try:
                check_pieces(f"{collision}: {f.stem}", pieces, float(mesh.volume))
                parts.append(PartGeom(f.stem, mesh, pieces, f, f"{collision.name}", f.stem in placed))
                continue
            except GeometryError:
                pass  # pieces do not match this mesh (other units?): decompose it afresh
        parts.append(PartGeom(f.stem, mesh, [], f, "coacd", f.stem in placed))
        pending.append(parts[-1])
    return parts, pending


def _coacd_part_pieces(
    part: PartGeom,
    near: list[PartGeom],
    gap: float,
    why_not: str,
    cache_dir: Path | None,
    coacd_seconds: float | None,
) -> tuple[list[np.ndarray], object]:
    """CoACD's pieces of a part the exact method did not apply to (``why_not``), through the gate: with a clearance,
    of the mesh offset inward by half of it (kept 0.8 x that from the neighbours' meshes); without, of the mesh as it
    is, shrunk by the part's tolerance against the neighbours' planning meshes. Returns (pieces, the gate's report)."""
    from mani_assembly.geometry.coacd import gated_coacd_pieces
    from mani_assembly.geometry.mesh_bvh import bvh_model, inward_offset

    v, f_ = part.welded()
    if gap > 0:
        decompose = trimesh.Trimesh(inward_offset(v, f_, gap / 2), f_, process=False)
        others = {o.name: fcl.CollisionObject(bvh_model(*o.welded())) for o in near}
        touch = 0.0
    else:
        decompose = trimesh.Trimesh(v, f_, process=False)
        others = {
            o.name: fcl.CollisionObject(bvh_model(inward_offset(*o.welded(), o.tolerance()), o.welded()[1]))
            for o in near
        }
        touch = part.tolerance()
    reference = float(part.mesh.volume) - 0.5 * gap * float(part.mesh.area)
    reason = why_not.split(": ", 1)[-1]
    try:
        pieces, gate = gated_coacd_pieces(
            f"{part.mesh_file} (part {part.name!r})",
            part.mesh,
            decompose,
            others,
            gap / 2,
            reference,
            cache_dir=cache_dir,
            touch_tolerance=touch,
            **({} if coacd_seconds is None else {"time_limit": coacd_seconds}),
        )
    except GeometryError as exc:
        raise PlanInputError(
            f"{exc} (the exact method did not apply: {reason}; --max-pieces raises its bound)"
        ) from exc
    gate.note = f"exact method did not apply: {reason}"
    return pieces, gate


def exact_part_pieces(
    part: PartGeom, near: list[PartGeom], gap: float, max_pieces: int | None = None
) -> tuple[list[np.ndarray], object]:
    """Exact convex pieces of ``part`` (metres, assembled) that keep half the clearance ``gap`` (m) to each of the
    parts ``near`` it where they meet (:func:`mani_assembly.geometry.exact.gated_exact_pieces`), and the gate's
    report. Raises :class:`~mani_assembly.geometry.exact.ExactDecompositionError` where the exact method does not
    apply, :class:`GeometryError` where its pieces fail the gate."""
    from mani_assembly.geometry.exact import MAX_PIECES, gated_exact_pieces
    from mani_assembly.geometry.mesh_bvh import bvh_model, inward_offset

    v, f = part.welded()
    others = {o.name: trimesh.Trimesh(*o.welded(), process=False) for o in near}
    touching = {
        o.name: fcl.CollisionObject(bvh_model(inward_offset(*o.welded(), o.tolerance()), o.welded()[1])) for o in near
    }
    touch = part.tolerance() + max((o.tolerance() for o in near), default=0.0)
    volume, area = float(part.mesh.volume), float(part.mesh.area)
    return gated_exact_pieces(
        f"{part.mesh_file} (part {part.name!r})",
        v,
        f,
        others,
        gap / 2,
        volume,
        volume - 0.5 * gap * area,
        touch_tolerance=touch if gap > 0 else part.tolerance(),
        touching_others=touching,
        max_pieces=MAX_PIECES if max_pieces is None else max_pieces,
    )


def expected_pieces_volume(volume: float, area: float, clearance: float) -> float:
    """The volume physics pieces fill when shrunk by half the clearance: ``V - clearance / 2 x A`` (first order)."""
    return volume - 0.5 * clearance * area
