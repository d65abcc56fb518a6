"""The planner's input: a folder of part meshes in the assembled pose, read, unit-converted and validated.

Collision pieces come from a ``collision.json`` beside the meshes (or one folder up, as in ``assets/<assembly>/``)
when it has a group for every part and each group matches its mesh's volume; otherwise from CoACD (no remesh).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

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


def read_mesh(path: Path, scale: float) -> trimesh.Trimesh:
    """Read one mesh (OBJ/STL/PLY) without merging vertices, scaled to metres; must be non-empty and watertight."""
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on bad files
        raise PlanInputError(f"{path}: cannot be read as a mesh ({exc})") from exc
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise PlanInputError(f"{path}: the mesh is empty (no faces)")
    if not mesh.is_watertight:
        merged = mesh.copy()
        merged.merge_vertices()
        if not merged.is_watertight:
            raise PlanInputError(f"{path}: the mesh is not watertight (it has open edges); close it before planning")
        mesh = merged
    mesh = trimesh.Trimesh(np.asarray(mesh.vertices) * scale, np.asarray(mesh.faces), process=False)
    if mesh.volume <= 0:
        raise PlanInputError(f"{path}: the mesh has no volume ({mesh.volume:.3g} m^3); are its faces inside out?")
    return mesh


def to_manifold(mesh: trimesh.Trimesh) -> Manifold:
    return Manifold(Mesh(np.asarray(mesh.vertices, dtype=np.float32), np.asarray(mesh.faces, dtype=np.uint32)))


def check_overlaps(parts: list[PartGeom]) -> int:
    """Raise if two parts overlap in the assembled pose (which pair, how deep); returns the pairs checked."""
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
                raise PlanInputError(
                    f"parts {a.name!r} ({a.mesh_file.name}) and {b.name!r} ({b.mesh_file.name}) overlap in the "
                    f"assembled pose: {vol * 1e9:.3f} mm^3, {depth * 1e3:.3f} mm deep"
                )
    return checked


def _collision_file(folder: Path, names: list[str]) -> Path | None:
    for candidate in (folder / "collision.json", folder.parent / "collision.json"):
        if candidate.is_file():
            groups, _ = load_pieces(candidate)
            if all(n in groups for n in names):
                return candidate
    return None


def load_parts(folder: str | Path, units: str = "m", coacd_threshold: float = 0.02) -> list[PartGeom]:
    """Read and validate every mesh in ``folder`` (sorted by name); raises :class:`PlanInputError` on bad input."""
    from mani_assembly.geometry.coacd import coacd_pieces

    folder = Path(folder)
    scale = unit_scale(units)
    if not folder.is_dir():
        raise PlanInputError(f"{folder}: not a folder of part meshes")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in MESH_SUFFIXES)
    if len(files) < 2:
        raise PlanInputError(f"{folder}: needs at least 2 part meshes ({', '.join(MESH_SUFFIXES)}), found {len(files)}")
    names = [f.stem for f in files]
    if len(set(names)) != len(names):
        raise PlanInputError(f"{folder}: two meshes share a name: {sorted(names)}")
    meshes = {f.stem: read_mesh(f, scale) for f in files}
    collision = _collision_file(folder, names)
    groups = load_pieces(collision)[0] if collision else {}
    parts = []
    for f in files:
        mesh = meshes[f.stem]
        if f.stem in groups:
            try:
                check_pieces(f"{collision}: {f.stem}", groups[f.stem], float(mesh.volume))
                parts.append(PartGeom(f.stem, mesh, groups[f.stem], f, f"{collision.name}"))
                continue
            except GeometryError:
                pass  # pieces do not match this mesh (other units?): decompose it afresh
        parts.append(PartGeom(f.stem, mesh, coacd_pieces(str(f), mesh, threshold=coacd_threshold), f, "coacd"))
    check_overlaps(parts)
    return parts
