"""Build, verify and load the FMB peg/board collision assets (``mani-assembly assets build``).

Layout under ``assets/fmb/<peg>/`` (metres):
- ``peg.json``: the peg's exact convex pieces (group ``peg``) and its dimensions;
- ``board_c<clearance in um>um.json``: the board's exact convex pieces (group ``board``) for one clearance, and
  ``board_c<um>um_ch<chamfer in um>um.json`` for a board with a lead-in chamfer (the presets of ``fmb.PRESETS``);
- ``peg.obj``, ``board.obj``: visual meshes (the board at the default clearance).

Every file passes the verification gate before it is written, and the env loads the files without recomputation.
A clearance that is not shipped is built in memory on first use (0.05 s), through the same gate.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from manifold3d import CrossSection

from mani_assembly.cad import DEFAULT_CLEARANCE_M, fmb
from mani_assembly.geometry import (
    GeometryError,
    check_clearance,
    check_pieces,
    convex_decomposition_2d,
    extrude_convex_2d,
    load_pieces,
    save_pieces,
)
from mani_assembly.geometry.lead_in import lead_in_wedges
from mani_assembly.paths import assets_dir

MM = 1e-3
LADDER_CLEARANCES_MM: tuple[float, ...] = (3.0, 2.0, 1.0, 0.5, 0.25)


@dataclass(frozen=True)
class FMBAsset:
    """Verified collision geometry of one peg and its board at one clearance (metres, peg and board frames)."""

    peg: str
    clearance: float
    chamfer: float
    peg_pieces: list[np.ndarray]
    board_pieces: list[np.ndarray]
    meta: dict

    @property
    def goal_depth(self) -> float:
        return self.meta["goal_depth"]

    @property
    def grasp_height(self) -> float:
        return self.meta["grasp_height"]


def _um(clearance_mm: float) -> int:
    return int(round(clearance_mm * 1000))


def board_file_name(clearance_mm: float, chamfer_mm: float = 0.0) -> str:
    lead_in = f"_ch{_um(chamfer_mm)}um" if chamfer_mm > 0 else ""
    return f"board_c{_um(clearance_mm)}um{lead_in}.json"


def peg_pieces(name: str) -> list[np.ndarray]:
    """Exact convex pieces of the peg (metres, peg frame)."""
    return [extrude_convex_2d(p * MM, 0.0, fmb.PEG_LENGTH * MM) for p in convex_decomposition_2d(fmb.peg_profile(name))]


def board_pieces(name: str, clearance_mm: float, chamfer_mm: float = 0.0) -> list[np.ndarray]:
    """Exact convex pieces of the board (metres, board frame): the holed slab and the solid floor under the hole.

    With a chamfer, the slab's top ``chamfer_mm`` is the square minus the hole's top contour
    (:func:`fmb.chamfer_profile`) plus one convex wedge per hole edge under its bevel.
    """
    slab_top = -chamfer_mm * MM if chamfer_mm > 0 else 0.0
    ring = [
        extrude_convex_2d(p * MM, -fmb.HOLE_DEPTH * MM, slab_top)
        for p in convex_decomposition_2d(fmb.board_region(name, clearance_mm))
    ]
    if chamfer_mm > 0:
        bottom, top = fmb.hole_polygon(name, clearance_mm), fmb.chamfer_profile(name, clearance_mm, chamfer_mm)
        square = CrossSection.square((fmb.BOARD_SIZE, fmb.BOARD_SIZE), center=True)
        ring += [
            extrude_convex_2d(p * MM, -chamfer_mm * MM, 0.0)
            for p in convex_decomposition_2d(square - CrossSection([top]))
        ]
        ring += [wedge * MM for wedge in lead_in_wedges(bottom, top, chamfer_mm)]
    floor_square = CrossSection.square((fmb.BOARD_SIZE, fmb.BOARD_SIZE), center=True)
    floor = [
        extrude_convex_2d(p * MM, -fmb.BOARD_THICKNESS * MM, -fmb.HOLE_DEPTH * MM)
        for p in convex_decomposition_2d(floor_square)
    ]
    return ring + floor


def goal_transform() -> np.ndarray:
    """The fully inserted peg pose in the board frame (4x4, metres)."""
    t = np.eye(4)
    t[2, 3] = -fmb.GOAL_DEPTH * MM
    return t


def verify_fmb_asset(
    name: str, clearance_mm: float, pegs: list[np.ndarray], board: list[np.ndarray], chamfer_mm: float = 0.0
) -> dict:
    """The verification gate: sound pieces, volumes within 2 % (a chamfer's within 2 % of its own cut volume), and
    the inserted peg keeps >= 0.8 x clearance."""
    peg_report = check_pieces(f"peg {name!r}", pegs, fmb.peg_solid(name).volume() * MM**3)
    label = f"board {name!r} (clearance {clearance_mm} mm, chamfer {chamfer_mm} mm)"
    solid = fmb.board_solid(name, clearance_mm, chamfer_mm)
    board_report = check_pieces(label, board, solid.volume() * MM**3)
    if chamfer_mm > 0:  # the bevels' volume is < 1 % of the board: check it on its own, against the air-side cut
        sharp = fmb.board_solid(name, clearance_mm).volume() * MM**3
        cut, removed = sharp - solid.volume() * MM**3, sharp - board_report["union_volume"]
        if abs(removed - cut) > 0.02 * cut:
            raise GeometryError(f"{label}: the pieces bevel {removed:.4g} m^3 away, the chamfer cut is {cut:.4g} m^3")
    gap = check_clearance(
        f"peg {name!r} inserted in its board (clearance {clearance_mm} mm)",
        pegs,
        board,
        clearance_mm * MM,
        transform_moving=goal_transform(),
    )
    return {
        "peg": name,
        "clearance_mm": clearance_mm,
        "chamfer_mm": chamfer_mm,
        "peg_pieces": len(pegs),
        "board_pieces": len(board),
        "peg_volume_error": peg_report["volume_error"],
        "board_volume_error": board_report["volume_error"],
        "min_gap_mm": gap.distance / MM,
        "min_gap_pieces": [gap.index_a, gap.index_b],
    }


def _peg_meta(name: str) -> dict:
    dims = fmb.peg_dims(name)
    return {
        "peg": name,
        "length": fmb.PEG_LENGTH * MM,
        "width_x": round(dims.width_x * MM, 8),
        "width_y": round(dims.width_y * MM, 8),
        "convex_profile": dims.convex,
        "grasp_height": fmb.GRASP_HEIGHT * MM,
    }


def _board_meta(name: str, clearance_mm: float, chamfer_mm: float = 0.0) -> dict:
    meta = {
        "peg": name,
        "clearance": clearance_mm * MM,
        "board_size": fmb.BOARD_SIZE * MM,
        "board_thickness": fmb.BOARD_THICKNESS * MM,
        "hole_depth": fmb.HOLE_DEPTH * MM,
        "goal_depth": fmb.GOAL_DEPTH * MM,
    }
    return {**meta, "chamfer": chamfer_mm * MM} if chamfer_mm > 0 else meta


def _write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    lines = [f"v {x:.8f} {y:.8f} {z:.8f}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def _write_manifold_obj(path: Path, solid) -> None:
    mesh = solid.to_mesh()
    _write_obj(path, np.asarray(mesh.vert_properties)[:, :3].astype(np.float64) * MM, np.asarray(mesh.tri_verts))


def build_fmb_assets(
    out_root: Path | None = None,
    pegs: tuple[str, ...] = fmb.PEG_NAMES,
    clearances_mm: tuple[float, ...] = LADDER_CLEARANCES_MM,
) -> list[dict]:
    """Build, verify and write the FMB assets: the clearance ladder (no chamfer) and every chamfered preset of
    ``fmb.PRESETS``; returns one gate report per (peg, clearance, chamfer)."""
    out_root = Path(out_root) if out_root is not None else assets_dir() / "fmb"
    reports = []
    for name in pegs:
        folder = out_root / name
        folder.mkdir(parents=True, exist_ok=True)
        pegs_m = peg_pieces(name)
        shapes = [(c, 0.0) for c in clearances_mm]
        shapes += [(p.clearance_mm, p.chamfer_mm) for p in fmb.PRESETS.values() if p.chamfer_mm > 0]
        boards = {shape: board_pieces(name, *shape) for shape in shapes}
        for (c, ch), board in boards.items():  # verify everything before writing anything
            reports.append(verify_fmb_asset(name, c, pegs_m, board, ch))
        save_pieces(folder / "peg.json", {"peg": pegs_m}, _peg_meta(name))
        for (c, ch), board in boards.items():
            save_pieces(folder / board_file_name(c, ch), {"board": board}, _board_meta(name, c, ch))
        _write_manifold_obj(folder / "peg.obj", fmb.peg_solid(name))
        _write_manifold_obj(folder / "board.obj", fmb.board_solid(name, DEFAULT_CLEARANCE_M / MM))
    index = {"schema_version": 1, "pegs": list(pegs), "clearances_mm": list(clearances_mm), "reports": reports}
    (out_root / "index.json").write_text(json.dumps(index, indent=1, sort_keys=True) + "\n")
    return reports


@functools.lru_cache(maxsize=64)
def load_fmb_asset(name: str, clearance: float = DEFAULT_CLEARANCE_M, chamfer: float = 0.0) -> FMBAsset:
    """Load a peg and its board at ``clearance`` (metres per side) with a lead-in ``chamfer`` (metres, 0: a sharp
    edge) from ``assets/fmb``, or build and gate it."""
    if name not in fmb.PEG_NAMES:
        raise ValueError(f"peg {name!r} is not one of: {', '.join(fmb.PEG_NAMES)}")
    if chamfer < 0:
        raise ValueError(f"chamfer must be >= 0 (metres), got {chamfer}")
    clearance_mm, chamfer_mm = clearance / MM, chamfer / MM
    folder = assets_dir() / "fmb" / name
    board_path = folder / board_file_name(clearance_mm, chamfer_mm)
    if (folder / "peg.json").is_file() and board_path.is_file():
        peg_groups, peg_meta = load_pieces(folder / "peg.json")
        board_groups, board_meta = load_pieces(board_path)
        pegs_m, board = peg_groups["peg"], board_groups["board"]
    else:
        pegs_m, board = peg_pieces(name), board_pieces(name, clearance_mm, chamfer_mm)
        verify_fmb_asset(name, clearance_mm, pegs_m, board, chamfer_mm)
        peg_meta, board_meta = _peg_meta(name), _board_meta(name, clearance_mm, chamfer_mm)
    return FMBAsset(name, clearance, chamfer, pegs_m, board, {**peg_meta, **board_meta})
