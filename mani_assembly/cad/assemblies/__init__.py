"""The six benchmark assemblies: procedural CAD (manifold3d), exact collision pieces, the FCL gate, previews.

``build_assembly_assets(name, assets_root)`` writes, for one assembly, into ``assets_root/<name>/``:

- ``parts/<part>.obj``: each part's mesh in the assembled pose, metres (the planner's input);
- ``collision.json``: the verified exact convex pieces of every part (groups keyed by part name, metres);
- ``collision_ch<chamfer in um>um.json``: the same with a lead-in chamfer at the opening of every joint's hole (the
  ``paper`` preset of :data:`mani_assembly.cad.fmb.PRESETS`, :func:`joint_lead_ins`), through the same gate;
- ``manifest.json``: parts, joints, colours, volumes, and the measured gate numbers;
- ``preview.png``: the assembled and an exploded view.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from manifold3d import Manifold

from mani_assembly.cad import DEFAULT_CLEARANCE_M, fmb
from mani_assembly.cad.assemblies._common import Assembly, LeadIn, joint_lead_ins, part_manifold, part_pieces
from mani_assembly.geometry import GeometryError, check_clearance, check_pieces, save_pieces

ASSEMBLY_NAMES: tuple[str, ...] = ("beams", "stool", "plumber_block", "gamepad", "toy_car", "drone")

OVERLAP_TOLERANCE_M3 = 1e-10
"""Largest intersection volume allowed between two parts in the assembled pose (0.1 mm^3): touching faces only."""


def _family(name: str) -> Any:
    if name not in ASSEMBLY_NAMES:
        raise ValueError(f"assembly {name!r} is not one of: {', '.join(ASSEMBLY_NAMES)}")
    return importlib.import_module(f"mani_assembly.cad.assemblies.{name}")


def get_assembly(name: str, params: Any = None, variant: str | None = None) -> Assembly:
    """The assembly spec (mm) of one of :data:`ASSEMBLY_NAMES`: the shipped one, or with ``params`` (that family's
    ``Params``) a variant of it, named ``variant``."""
    return _family(name).assembly(params, variant or name)


def family_params(name: str, values: dict[str, Any] | None = None) -> Any:
    """The ``Params`` of family ``name`` from a JSON-like dict (missing keys keep the shipped values)."""
    cls = _family(name).Params
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = set(values or {}) - known
    if unknown:
        raise ValueError(f"{name}: unknown parameters {sorted(unknown)}; the family has {sorted(known)}")
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in (values or {}).items()}
    return cls(**fields)


def sample_params(name: str, rng: np.random.Generator) -> Any:
    """One seeded draw of family ``name``'s ``Params``."""
    return _family(name).Params.sample(rng)


def manifold_to_trimesh(solid: Manifold, scale: float = 1.0) -> trimesh.Trimesh:
    mesh = solid.to_mesh()
    verts = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3] * scale
    return trimesh.Trimesh(verts, np.asarray(mesh.tri_verts, dtype=np.int64), process=False)


def write_obj(path: Path, mesh: trimesh.Trimesh) -> None:
    """A plain, deterministic OBJ (vertices to 10 nm): byte-identical on rebuild."""
    lines = [f"v {x:.8f} {y:.8f} {z:.8f}" for x, y, z in np.asarray(mesh.vertices)]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(mesh.faces)]
    path.write_text("\n".join(lines) + "\n")


def overlap_report(name_a: str, a: Manifold, name_b: str, b: Manifold) -> tuple[float, float]:
    """Intersection volume (m^3) of two parts and its depth (smallest extent of the intersection, m)."""
    inter = a ^ b
    vol = inter.volume()
    if vol <= 0:
        return 0.0, 0.0
    lo, hi = np.asarray(inter.bounding_box()[:3]), np.asarray(inter.bounding_box()[3:])
    return float(vol), float((hi - lo).min())


def verify_assembly(
    spec: Assembly, chamfer_mm: float = 0.0
) -> tuple[dict[str, trimesh.Trimesh], dict[str, list[np.ndarray]], dict[str, Any]]:
    """Meshes and pieces (metres) of every part, after the gate: sound pieces, no overlap, every joint clear.

    With ``chamfer_mm`` > 0 every joint's hole gets a lead-in (:func:`joint_lead_ins`), and the gate also checks that
    the pieces bevel away the volume that the solid's own cut removes (within 2 %).
    """
    lead_ins: dict[str, tuple[LeadIn, ...]] = joint_lead_ins(spec, chamfer_mm) if chamfer_mm > 0 else {}
    solids_m = {p.name: part_manifold(p, lead_ins.get(p.name, ())).scale([1e-3] * 3) for p in spec.parts}
    meshes = {name: manifold_to_trimesh(s) for name, s in solids_m.items()}
    pieces = {p.name: [piece * 1e-3 for piece in part_pieces(p, lead_ins.get(p.name, ()))] for p in spec.parts}
    report: dict[str, Any] = {"parts": {}, "overlaps_checked": 0, "joints": []}
    union_m3 = {}
    for name, mesh in meshes.items():
        if not mesh.is_watertight:
            raise GeometryError(f"{spec.name}/{name}: the generated mesh is not watertight")
        numbers = check_pieces(f"{spec.name}/{name}", pieces[name], solids_m[name].volume())
        union_m3[name] = numbers["union_volume"]
        report["parts"][name] = {
            "volume_m3": round(solids_m[name].volume(), 12),
            "pieces": int(numbers["pieces"]),
            "volume_error": round(numbers["volume_error"], 9),
        }
    for part in spec.parts:
        if part.name not in lead_ins:
            continue
        sharp = part_manifold(part).volume() * 1e-9
        cut = sharp - solids_m[part.name].volume()
        removed = sharp - union_m3[part.name]
        if abs(removed - cut) > 0.02 * cut:
            raise GeometryError(
                f"{spec.name}/{part.name}: the pieces bevel {removed:.4g} m^3 away, the lead-in cut is {cut:.4g} m^3"
            )
        report["parts"][part.name]["lead_ins"] = [
            {"prism": lead.prism, "hole": lead.hole, "end": lead.end, "chamfer_m": lead.chamfer * 1e-3}
            for lead in lead_ins[part.name]
        ]
        report["parts"][part.name]["lead_in_volume_m3"] = round(cut, 12)
    names = list(solids_m)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            vol, depth = overlap_report(a, solids_m[a], b, solids_m[b])
            if vol > OVERLAP_TOLERANCE_M3:
                raise GeometryError(
                    f"{spec.name}: parts {a!r} and {b!r} overlap in the assembled pose by {vol * 1e9:.3f} mm^3 "
                    f"({depth * 1e3:.3f} mm deep; tolerance {OVERLAP_TOLERANCE_M3 * 1e9:.3f} mm^3)"
                )
            report["overlaps_checked"] += 1
    part_by_name = {p.name: p for p in spec.parts}
    for joint in spec.joints:
        section = [piece * 1e-3 for k in joint.section for piece in part_by_name[joint.part].prisms[k].pieces()]
        d = check_clearance(
            f"{spec.name}: joint {joint.part}{list(joint.section)} in {joint.other}",
            section,
            pieces[joint.other],
            DEFAULT_CLEARANCE_M,
        )
        report["joints"].append({"part": joint.part, "other": joint.other, "gap_m": round(d.distance, 9)})
    return meshes, pieces, report


def render_preview(path: Path, meshes: dict[str, trimesh.Trimesh], colors: dict[str, tuple], title: str) -> None:
    """Assembled and exploded views side by side (matplotlib, no GPU)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    centre = np.mean([m.bounds.mean(axis=0) for m in meshes.values()], axis=0)
    size = float(np.ptp(np.concatenate([m.bounds for m in meshes.values()]), axis=0).max())
    fig = plt.figure(figsize=(10, 5), dpi=80)
    for k, (label, factor) in enumerate((("assembled", 0.0), ("exploded", 0.8))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        lim = size * (0.6 + factor * 0.8)
        for name, mesh in meshes.items():
            offset = (mesh.bounds.mean(axis=0) - centre) * factor * 1.5
            tris = mesh.vertices[mesh.faces] + offset
            ax.add_collection3d(
                Poly3DCollection(tris, facecolor=colors[name], edgecolor=(0, 0, 0, 0.15), linewidths=0.2)
            )
        ax.set_xlim(centre[0] - lim, centre[0] + lim)
        ax.set_ylim(centre[1] - lim, centre[1] + lim)
        ax.set_zlim(centre[2] - lim, centre[2] + lim)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=25, azim=-60)
        ax.set_axis_off()
        ax.set_title(f"{title}: {label}")
    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


ASSEMBLY_PRESETS: tuple[str, ...] = ("plan", "paper")
"""Joint geometries of ``AssemblyStep-v1(preset=...)``: ``plan``, the pieces the plan was made with (sharp holes for
the shipped assemblies); ``paper``, the same parts with the FMB ``paper`` board's lead-in at every joint's opening."""


def lead_in_collision_name(chamfer_mm: float) -> str:
    """The file name of an assembly's collision pieces with ``chamfer_mm`` lead-ins (beside ``collision.json``)."""
    return f"collision_ch{int(round(chamfer_mm * 1000))}um.json"


def build_assembly_assets(name: str, assets_root: Path) -> dict[str, Any]:
    """Generate, verify and write one shipped assembly's assets under ``assets_root/name``; returns a summary.

    Both geometries are written: sharp holes (``collision.json``, what the plans were made with) and the ``paper``
    preset's lead-ins (:func:`lead_in_collision_name`). The lead-ins only take material away from the holes'
    openings, so every planned path stays as clear as it was. The part meshes (``parts/``) are the sharp ones.
    """
    return write_assembly_assets(get_assembly(name), Path(assets_root) / name)


def write_assembly_assets(
    spec: Assembly,
    out: Path,
    clearance_m: float = DEFAULT_CLEARANCE_M,
    lead_in: bool = True,
    preview: bool = True,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Verify ``spec`` and write its parts, collision pieces and manifest into ``out``; returns a summary.

    ``clearance_m``: the joint clearance the spec was drawn with (recorded; the gate checks at least the default).
    ``lead_in``: also the ``paper`` preset's lead-in pieces. ``extra``: more manifest keys (a variant's family and
    parameters).
    """
    name = spec.name
    meshes, pieces, report = verify_assembly(spec)
    out = Path(out)
    _write_part_meshes(out / "parts", meshes)
    meta = {"assembly": name, "clearance_m": clearance_m, "source": "exact (extruded regions)"}
    save_pieces(out / "collision.json", pieces, meta)
    colors = {p.name: p.color for p in spec.parts}
    manifest = _manifest(spec, clearance_m, report, extra)
    if lead_in:
        manifest["lead_in"] = _write_lead_in_pieces(spec, out, meta)
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    if preview:
        render_preview(out / "preview.png", meshes, colors, name)
    return {
        "assembly": name,
        "parts": len(meshes),
        "pieces": sum(len(v) for v in pieces.values()),
        "joints_checked": len(report["joints"]),
        "min_joint_gap_m": min((j["gap_m"] for j in report["joints"]), default=None),
        "overlaps_checked": report["overlaps_checked"],
        "out": str(out),
    }


def _write_part_meshes(folder: Path, meshes: dict[str, trimesh.Trimesh]) -> None:
    """One OBJ per part in ``folder``, after removing the OBJs of parts the assembly no longer has."""
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.obj"):
        if old.stem not in meshes:
            old.unlink()
    for part, mesh in meshes.items():
        write_obj(folder / f"{part}.obj", mesh)


def _manifest(spec: Assembly, clearance_m: float, report: dict[str, Any], extra: dict[str, Any] | None) -> dict:
    """``manifest.json``: the assembly, its parts' meshes and colours, its joints and the gate's report."""
    return {
        "schema_version": 1,
        "assembly": spec.name,
        "description": spec.description,
        "units": "m",
        "clearance_m": clearance_m,
        "parts": [{"name": p.name, "mesh": f"parts/{p.name}.obj", "color": list(p.color)} for p in spec.parts],
        "joints": [
            {"part": j.part, "section": list(j.section), "other": j.other, "insert_along": j.insert_along}
            for j in spec.joints
        ],
        "gate": report,
        **(extra or {}),
    }


def _write_lead_in_pieces(spec: Assembly, out: Path, meta: dict[str, Any]) -> dict[str, Any]:
    """The ``paper`` preset's collision pieces (chamfered lead-ins), verified and written beside ``collision.json``;
    returns the manifest's ``lead_in``."""
    chamfer_mm = fmb.PRESETS["paper"].chamfer_mm
    _, lead_in_pieces, lead_in_report = verify_assembly(spec, chamfer_mm)
    lead_in_file = lead_in_collision_name(chamfer_mm)
    save_pieces(out / lead_in_file, lead_in_pieces, {**meta, "preset": "paper", "lead_in_chamfer_m": chamfer_mm * 1e-3})
    return {
        "preset": "paper",
        "chamfer_m": chamfer_mm * 1e-3,
        "collision": lead_in_file,
        "gate": lead_in_report,
    }


__all__ = [
    "ASSEMBLY_NAMES",
    "ASSEMBLY_PRESETS",
    "build_assembly_assets",
    "family_params",
    "get_assembly",
    "lead_in_collision_name",
    "sample_params",
    "verify_assembly",
    "write_assembly_assets",
]
