"""Tiny hand-made assemblies with known answers (used by the tests and the docs), written as metre meshes + exact
pieces."""

from __future__ import annotations

import json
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
    each back in the assembly. ``pieces_mm``: exact convex pieces (mm, assembled) of some or all parts to ship as
    ``collision.json`` (metres, part-local frames), as a user with exact pieces would."""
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
        if pieces_mm is not None and name in pieces_mm:
            local_pieces[name] = [(q @ inv[:3, :3].T + inv[:3, 3]) * 1e-3 for q in pieces_mm[name]]
    (folder / "poses.json").write_text(json.dumps({"units": "mm", "parts": poses}, indent=1) + "\n")
    if pieces_mm is not None:
        save_pieces(folder / "collision.json", local_pieces, {"frame": "part-local", "units": "m"})
    return folder


def export_zero_clearance(name: str, folder: Path, seed: int = 0, with_pieces: bool = False) -> Path:
    """One of the six shipped assemblies, exported like real CAD: zero clearance, part-local STLs in mm and a poses
    file (``mani-assembly plan <folder> --units mm`` reads it; ``poses.json`` is found beside the meshes)."""
    from mani_assembly.cad.assemblies import family_params, get_assembly

    # holes exactly their pegs' size (a bore is the same 32-gon as its pin, so mating faces coincide)
    spec = get_assembly(name, family_params(name, {"clearance": 0.0}))
    solids = {p.name: part_manifold(p) for p in spec.parts}
    pieces = {p.name: part_pieces(p) for p in spec.parts} if with_pieces else None
    return write_part_local(folder, solids, seed, pieces)


def _bracket_design(segments: int) -> dict:
    """The bracket assembly as a CAD user draws it: per part, the solid (boxes and cylinders, mm, combined by
    booleans) and a function giving the same geometry as exact convex pieces (boxes, extruded 2D regions)."""
    from manifold3d import CrossSection, Manifold

    from mani_assembly.geometry import extrude_region

    def corners(x0, y0, z0, x1, y1, z1):
        return np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)], dtype=np.float64)

    def extruded(*regions):
        return lambda: [q for region, lo, hi in regions for q in extrude_region(region, lo, hi)]

    def box(x0, y0, z0, x1, y1, z1):
        return Manifold.cube([x1 - x0, y1 - y0, z1 - z0]).translate([x0, y0, z0])

    def circle(r, x=0.0, y=0.0):
        return CrossSection.circle(r, segments).translate([x, y])

    def cylinder(r, z0, z1, x=0.0, y=0.0):
        return Manifold.extrude(circle(r, x, y), z1 - z0).translate([0.0, 0.0, z0])

    def square(x0, y0, x1, y1):
        return CrossSection.square([x1 - x0, y1 - y0]).translate([x0, y0])

    # room for two Panda hands (about 64 mm across) between the pins, the bracket's flange and the holding grasp
    holes = (-100.0, 100.0)
    plate = box(-120, -25, 0, 120, 25, 12)
    for x in holes:
        plate = plate - cylinder(4.0, 4.0, 12.0, x)  # blind: 8 mm deep, 4 mm of floor
    # exact pieces of the drilled layer: the plate less a 12 mm square around each hole, and each square less its
    # hole (decomposed alone, the square keeps its pieces >= 2 mm thick: no slivers fanning out to the plate's corners)
    drilled = [square(-120, -25, 120, 25)]
    for x in holes:
        drilled[0] = drilled[0] - square(x - 6, -6, x + 6, 6)
        drilled.append(square(x - 6, -6, x + 6, 6) - circle(4.0, x))
    u_boxes = ((-70, -15, 12, -20, 15, 17), (-70, -15, 17, -20, -10, 32), (-70, 10, 17, -20, 15, 32))
    l_boxes = ((-65, -10, 17, -25, 10, 25), (-65, -10, 25, -57, 10, 60))
    design = {
        "plate": (plate, extruded((square(-120, -25, 120, 25), 0.0, 4.0), *((r, 4.0, 12.0) for r in drilled))),
        # U: 5 mm base and walls, open upward (along x)
        "channel": (
            box(-70, -15, 12, -20, 15, 32) - box(-70, -10, 17, -20, 10, 32),
            lambda: [corners(*b) for b in u_boxes],
        ),
        # L: foot in the slot, flange up
        "bracket": (box(*l_boxes[0]) + box(*l_boxes[1]), lambda: [corners(*b) for b in l_boxes]),
    }
    for side, x in zip(("left", "right"), holes, strict=True):
        design[f"pin_{side}"] = (
            cylinder(4.0, 4.0, 12.0, x) + cylinder(6.0, 12.0, 22.0, x),
            extruded((circle(4.0, x), 4.0, 12.0), (circle(6.0, x), 12.0, 22.0)),
        )
    return design


def bracket_assembly(segments: int = 48) -> dict:
    """A small assembly modelled the way a CAD user would (manifold3d booleans, mm, zero clearance), not by our
    generator: a base plate with two blind holes, a U-channel resting on it, an L-bracket whose foot slides into the
    channel's slot, and two headed pins in the blind holes (heads 10 mm tall: a 4 mm head leaves no grasp 3 mm off
    the plate). Concave parts throughout; every hole is exactly its pin's size (the same ``segments``-gon).
    Returns part -> manifold3d solid (mm, assembled)."""
    return {n: solid for n, (solid, _) in _bracket_design(segments).items()}


BRACKET_EXACT = ("plate", "pin_left", "pin_right")
"""Parts of the bracket assembly shipped with exact pieces (CoACD, through the gate, does the channel and the
bracket). The plate: its blind holes are exactly the pins' size and CoACD's hulls fill them at every threshold
(measured on a 100 mm version: 11 pieces at 0.05 and 18 at 0.02, both filling the holes; 12 and 16 CPU s). The pins:
their CoACD hulls pass the gate, but a pin standing in its fixture on them rocks (drop test: 0.25 or 0.8 mm of
settling for start poses 1 um apart), on the exact pieces it settles 0.251 mm every time."""


def bracket_pieces(segments: int = 48, parts=BRACKET_EXACT) -> dict[str, list[np.ndarray]]:
    """Exact convex pieces (mm, assembled) of ``parts`` of :func:`bracket_assembly` (every part is prismatic), from
    the same boxes and regions, as a CAD user who can export them would supply them."""
    design = _bracket_design(segments)
    return {n: design[n][1]() for n in parts}


def export_bracket(folder: Path, seed: int = 0, segments: int = 48, exact=BRACKET_EXACT) -> Path:
    """The bracket assembly as a CAD export: part-local STLs in mm, ``poses.json``, and ``collision.json`` with exact
    pieces for the ``exact`` parts only (the planner decomposes the others with CoACD, through the gate)."""
    solids = bracket_assembly(segments)
    pieces = bracket_pieces(segments, exact) if exact else None
    return write_part_local(folder, solids, seed, pieces)


def slider_assembly(segments: int = 32) -> dict:
    """A concave 4-part assembly drawn as a CAD user would (manifold3d booleans, mm, **touching faces**: every hole is
    exactly its pin's ``segments``-gon, the slider fills its channel's width): a 100 x 60 x 30 base with a 40 mm wide,
    10 mm deep channel along x and two blind holes (r 4, 12 deep) in the channel's floor, two pins (r 4, 32 long)
    standing in them, and a 50 x 40 x 10 slider in the channel with two through holes over the pins (the pins stand
    10 mm proud of it). No part has exact pieces supplied: the planner decomposes all four. Returns part ->
    manifold3d solid (mm, assembled)."""
    from manifold3d import CrossSection, Manifold

    def box(x0, y0, z0, x1, y1, z1):
        return Manifold.cube([x1 - x0, y1 - y0, z1 - z0]).translate([x0, y0, z0])

    def cylinder(r, z0, z1, x=0.0, y=0.0):
        return Manifold.extrude(CrossSection.circle(r, segments).translate([x, y]), z1 - z0).translate([0, 0, z0])

    holes = (-15.0, 15.0)
    base = box(-50, -30, 0, 50, 30, 30) - box(-60, -20, 20, 60, 20, 40)
    slider = box(-25, -20, 20, 25, 20, 30)
    for x in holes:
        base = base - cylinder(4.0, 8.0, 20.0, x)
        slider = slider - cylinder(4.0, 10.0, 40.0, x)
    solids = {"base": base, "slider": slider}
    for side, x in zip(("left", "right"), holes, strict=True):
        solids[f"pin_{side}"] = cylinder(4.0, 8.0, 40.0, x)
    return solids


def export_slider(folder: Path, seed: int = 0, segments: int = 32) -> Path:
    """:func:`slider_assembly` as a CAD export: part-local STLs in mm and ``poses.json``, no collision pieces
    (``mani-assembly plan <folder> --units mm`` decomposes every part itself)."""
    return write_part_local(folder, slider_assembly(segments), seed)


def rounded_assembly(segments: int = 96) -> dict:
    """A high-resolution 3-part assembly with rounded edges (manifold3d booleans, mm, **touching faces**), as a CAD
    export with fillets comes: an 80 x 50 x 20 base with 2 mm rounded edges (the hull of ``segments``-gon spheres,
    about 9,000 faces) and two blind holes (r 4, 12 deep; 64-gons), two pins (r 4, 32 long, the holes' own 64-gons)
    standing in them, and a 60 x 40 x 10 cover with 2 mm rounded edges set on the base's top face, with two through
    holes over the pins (the pins stand 10 mm proud of it). Returns part -> manifold3d solid (mm, assembled)."""
    from manifold3d import CrossSection, Manifold

    def rounded_box(x0, y0, z0, x1, y1, z1, r=2.0):
        corners = [(x, y, z) for x in (x0 + r, x1 - r) for y in (y0 + r, y1 - r) for z in (z0 + r, z1 - r)]
        return Manifold.batch_hull([Manifold.sphere(r, segments).translate(c) for c in corners])

    def cylinder(r, z0, z1, x=0.0):
        return Manifold.extrude(CrossSection.circle(r, 64).translate([x, 0.0]), z1 - z0).translate([0, 0, z0])

    holes = (-20.0, 20.0)
    base = rounded_box(-40, -25, 0, 40, 25, 20)
    cover = rounded_box(-30, -20, 20, 30, 20, 30)
    solids = {}
    for side, x in zip(("left", "right"), holes, strict=True):
        base = base - cylinder(4.0, 8.0, 20.0, x)
        cover = cover - cylinder(4.0, 10.0, 40.0, x)
        solids[f"pin_{side}"] = cylinder(4.0, 8.0, 40.0, x)
    return {"base": base, "cover": cover, **solids}


def export_rounded(folder: Path, seed: int = 0, segments: int = 96) -> Path:
    """:func:`rounded_assembly` as a CAD export: part-local STLs in mm and ``poses.json``, no collision pieces."""
    return write_part_local(folder, rounded_assembly(segments), seed)
