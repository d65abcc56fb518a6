"""Reading the planner's input: a folder of part meshes (OBJ, STL, PLY) in some unit, and an optional poses file
that places part-local meshes; each mesh read, unit-converted, checked to be a closed solid, and assembled.

Errors name the file or part and the reason (:class:`PlanInputError`); units that look off by a factor warn
(:class:`PlanInputWarning`). The collision pieces are :mod:`planners.parts`' business.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import trimesh

UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "in": 0.0254, "ft": 0.3048}
MESH_SUFFIXES = (".obj", ".stl", ".ply")


class PlanInputError(ValueError):
    """Bad planner input; the message names the file or part and the reason."""


class PlanInputWarning(UserWarning):
    """Planner input that is probably wrong but can be planned (units that look off by a factor)."""


def unit_scale(units: str) -> float:
    if units not in UNITS:
        raise PlanInputError(f"unknown units {units!r}; use one of: {', '.join(UNITS)}")
    return UNITS[units]


def poses_file(folder: Path, poses: str | Path | None) -> str | Path | None:
    """The poses file that places the parts: ``poses``, else the folder's ``poses.json`` if it has one (None: the
    meshes are assembled as they are)."""
    if poses is None and (folder / "poses.json").is_file():
        return folder / "poses.json"
    return poses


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


def read_meshes(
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
    poses = poses_file(folder, poses)
    placed = read_poses(Path(poses), names, scale) if poses is not None else {}
    for n, m in placed.items():
        meshes[n] = trimesh.Trimesh(
            np.asarray(meshes[n].vertices) @ m[:3, :3].T + m[:3, 3], np.asarray(meshes[n].faces), process=False
        )
    largest = max(meshes, key=lambda n: float(meshes[n].extents.max()))
    message = units_warning(largest, float(meshes[largest].extents.max()), units)
    if message:
        warnings.warn(message, PlanInputWarning, stacklevel=3)  # at the caller of load_parts
    return files, meshes, placed
