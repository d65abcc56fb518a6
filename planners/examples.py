"""Tiny hand-made assemblies with known answers (used by the tests and the docs), written as metre meshes + exact
pieces."""

from __future__ import annotations

from pathlib import Path

import numpy as np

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
