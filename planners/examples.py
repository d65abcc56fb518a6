"""Tiny hand-made assemblies with known answers (used by the tests and the docs), written as metre meshes + exact
pieces."""

from __future__ import annotations

import json
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import trimesh

from mani_assembly.cad.assemblies import manifold_to_trimesh, write_obj
from mani_assembly.cad.assemblies._common import Part, Prism, bore, disk, part_manifold, part_pieces, rect
from mani_assembly.geometry import save_pieces


def peg_and_block() -> list[Part]:
    """A 60 x 40 x 20 mm block with a through hole and a round peg (r 6) with a head resting on it: the peg can only
    leave upward (+z)."""
    block = Part("block", (Prism(rect(0, 0, 60, 40) - bore(0, 0, 6.0), "z", 0.0, 20.0),), (0.4, 0.4, 0.6))
    peg = Part(
        "peg", (Prism(disk(0, 0, 6.0), "z", 2.0, 20.0), Prism(rect(0, 0, 24, 16), "z", 20.0, 40.0)), (0.8, 0.3, 0.2)
    )
    return [block, peg]


def stacked_boxes() -> list[Part]:
    """Two boxes, one on top of the other, nothing holding them together."""
    return [
        Part("bottom", (Prism(rect(0, 0, 50, 40), "z", 0.0, 20.0),), (0.4, 0.4, 0.6)),
        Part("top", (Prism(rect(0, 0, 40, 30), "z", 20.0, 40.0),), (0.8, 0.3, 0.2)),
    ]


def write_case(folder: Path, parts: list[Part], with_pieces: bool = True) -> Path:
    """Write part meshes (metres) and, optionally, their exact pieces as ``collision.json``; returns the folder."""
    folder.mkdir(parents=True, exist_ok=True)
    for p in parts:
        write_obj(folder / f"{p.name}.obj", manifold_to_trimesh(part_manifold(p), 1e-3))
    if with_pieces:
        save_pieces(folder / "collision.json", {p.name: [q * 1e-3 for q in part_pieces(p)] for p in parts}, {})
    return folder


def pieces_m(part: Part) -> list[np.ndarray]:
    return [q * 1e-3 for q in part_pieces(part)]


# --- test data that looks like real CAD ------------------------------------------------------------------------
_CAD_MODULES = ("_common", "beams", "stool", "plumber_block", "gamepad", "toy_car", "drone")


@contextmanager
def zero_clearance():
    """Build the generator's assemblies as designed, without its 0.5 mm joint clearance: holes exactly their pegs'
    size (a bore is the same 32-gon as its pin, so mating faces coincide), sockets exactly their arms'."""
    import importlib

    modules = [importlib.import_module(f"mani_assembly.cad.assemblies.{m}") for m in _CAD_MODULES]
    common = modules[0]
    saved = [{k: vars(m)[k] for k in ("CLEARANCE_MM", "C", "bore") if k in vars(m)} for m in modules]
    try:
        for m in modules:
            for k, v in (("CLEARANCE_MM", 0.0), ("C", 0.0), ("bore", common.disk)):
                if k in vars(m):
                    setattr(m, k, v)
        yield
    finally:
        for m, old in zip(modules, saved, strict=True):
            for k, v in old.items():
                setattr(m, k, v)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def write_part_local(folder: Path, solids_mm: dict, seed: int = 0, pieces_mm: dict | None = None) -> Path:
    """Write solids (manifold3d, mm, assembled pose) as a CAD export does: one STL per part in its own frame (centred
    on its bounding box, turned by a seeded random rotation), in mm, and ``poses.json`` (part -> 4x4, mm) that puts
    each back in the assembly. ``pieces_mm``: exact convex pieces (mm, assembled) to ship as ``collision.json``
    (metres, part-local frames), as a user with exact pieces would."""
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    poses, local_pieces = {}, {}
    for name, solid in solids_mm.items():
        mesh = manifold_to_trimesh(solid)
        pose = np.eye(4)
        pose[:3, :3] = _random_rotation(rng)
        pose[:3, 3] = mesh.bounds.mean(axis=0)
        inv = np.linalg.inv(pose)
        local = trimesh.Trimesh(mesh.vertices @ inv[:3, :3].T + inv[:3, 3], mesh.faces, process=False)
        local.export(folder / f"{name}.stl")
        poses[name] = np.round(pose, 12).tolist()
        if pieces_mm is not None:
            local_pieces[name] = [(q @ inv[:3, :3].T + inv[:3, 3]) * 1e-3 for q in pieces_mm[name]]
    (folder / "poses.json").write_text(json.dumps({"units": "mm", "parts": poses}, indent=1) + "\n")
    if pieces_mm is not None:
        save_pieces(folder / "collision.json", local_pieces, {"frame": "part-local", "units": "m"})
    return folder


def export_zero_clearance(name: str, folder: Path, seed: int = 0, with_pieces: bool = False) -> Path:
    """One of the six shipped assemblies, exported like real CAD: zero clearance, part-local STLs in mm and a poses
    file (``mani-assembly plan <folder> --units mm`` reads it; ``poses.json`` is found beside the meshes)."""
    from mani_assembly.cad.assemblies import get_assembly

    with zero_clearance():
        spec = get_assembly(name)
        solids = {p.name: part_manifold(p) for p in spec.parts}
        pieces = {p.name: part_pieces(p) for p in spec.parts} if with_pieces else None
    return write_part_local(folder, solids, seed, pieces)


def bracket_assembly(segments: int = 48) -> dict:
    """A small assembly modelled the way a CAD user would (manifold3d booleans, mm, zero clearance), not by our
    generator: a base plate with two blind holes, a U-channel resting on it, an L-bracket whose foot
    slides into the channel's slot, and two headed pins in the blind holes. Concave parts throughout; every hole is
    exactly its pin's size (the same ``segments``-gon)."""
    from manifold3d import CrossSection, Manifold

    def box(x0, y0, z0, x1, y1, z1):
        return Manifold.cube([x1 - x0, y1 - y0, z1 - z0]).translate([x0, y0, z0])

    def cylinder(r, z0, z1, x=0.0, y=0.0):
        return Manifold.extrude(CrossSection.circle(r, segments), z1 - z0).translate([x, y, z0])

    holes = (-38.0, 38.0)
    plate = box(-50, -25, 0, 50, 25, 12)
    for x in holes:
        plate = plate - cylinder(4.0, 4.0, 12.0, x)  # blind: 8 mm deep, 4 mm of floor
    channel = box(-25, -15, 12, 25, 15, 32) - box(-25, -10, 17, 25, 10, 32)  # U: 5 mm base and walls, open upward
    bracket = box(-20, -10, 17, 20, 10, 25) + box(12, -10, 25, 20, 10, 60)  # L: foot in the slot, flange up
    solids = {"plate": plate, "channel": channel, "bracket": bracket}
    for side, x in zip(("left", "right"), holes, strict=True):
        solids[f"pin_{side}"] = cylinder(4.0, 4.0, 12.0, x) + cylinder(6.0, 12.0, 16.0, x)
    return solids
