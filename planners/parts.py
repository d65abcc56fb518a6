"""The planner's parts: the meshes of :mod:`planners.part_input`, checked not to overlap, each with its convex
collision pieces.

Collision pieces come from a ``collision.json`` beside the meshes (or one folder up, as in ``assets/<assembly>/``)
for every part it has a group for (when the group matches its mesh's volume); the other parts are decomposed here:
exactly, by plane splits at their reflex edges (:mod:`mani_assembly.geometry.exact`), with the clearance made where
they meet the other parts (:mod:`mani_assembly.geometry.clearance`), and by CoACD (no remesh) only where the exact
method does not apply (an organic mesh, more pieces than ``max_pieces``). Every part's pieces go through the gate.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import fcl
import numpy as np
import trimesh
from manifold3d import Manifold, Mesh

from mani_assembly.geometry import GeometryError, check_pieces, load_pieces
from mani_assembly.geometry.mesh_bvh import penetration_tolerance
from planners.part_input import PlanInputError, read_meshes

OVERLAP_TOLERANCE_M3 = 1e-10
DENSITY_KG_M3 = 1200.0
"""Part density for the stability simulation (printed plastic)."""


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
    files, meshes, placed = read_meshes(folder, units, poses, repair)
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
