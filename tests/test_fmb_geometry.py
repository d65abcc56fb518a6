"""The FMB collision assets: exact decomposition, the verification gate, determinism of the build."""

from __future__ import annotations

import numpy as np
import pytest
from _lock import assert_rebuild_matches
from manifold3d import CrossSection

from mani_assembly.cad import DEFAULT_CLEARANCE_M, fmb
from mani_assembly.cad.fmb_assets import (
    LADDER_CLEARANCES_MM,
    board_file_name,
    board_pieces,
    build_fmb_assets,
    load_fmb_asset,
    peg_pieces,
    verify_fmb_asset,
)
from mani_assembly.geometry import GeometryError, check_pieces, convex_decomposition_2d, min_distance
from mani_assembly.paths import assets_dir


def _is_convex_ccw(poly: np.ndarray) -> bool:
    e = np.roll(poly, -1, axis=0) - poly
    cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
    return bool(np.all(cross >= -1e-9))


@pytest.mark.parametrize("name", fmb.PEG_NAMES)
def test_decomposition_is_exact_and_convex(name):
    region = fmb.board_region(name, 0.5)
    pieces = convex_decomposition_2d(region)
    assert all(_is_convex_ccw(p) for p in pieces)
    area = sum(CrossSection([p]).area() for p in pieces)
    union = CrossSection.batch_boolean([CrossSection([p]) for p in pieces], __import__("manifold3d").OpType.Add)
    assert area == pytest.approx(region.area(), rel=1e-9)  # no overlap ...
    assert union.area() == pytest.approx(region.area(), rel=1e-9)  # ... and no gap


@pytest.mark.parametrize("name", fmb.PEG_NAMES)
def test_every_shipped_asset_passes_the_gate(name):
    for clearance_mm in LADDER_CLEARANCES_MM:
        asset = load_fmb_asset(name, clearance_mm * 1e-3)
        report = verify_fmb_asset(name, clearance_mm, asset.peg_pieces, asset.board_pieces)
        assert report["min_gap_mm"] >= 0.8 * clearance_mm
        assert report["min_gap_mm"] <= clearance_mm + 1e-6  # the hole really is that tight
        assert report["board_volume_error"] < 1e-6 and report["peg_volume_error"] < 1e-6


def test_gate_names_the_piece_and_distance_of_an_intrusion():
    pegs = peg_pieces("three_prong")
    board = board_pieces("three_prong", 0.5)
    # push one board piece 0.3 mm towards the hole axis: the inserted peg then keeps less than 0.8 x 0.5 mm
    ring = [i for i, p in enumerate(board) if p[:, 2].max() > -1e-9]  # the holed slab, not the floor
    k = min(ring, key=lambda i: np.linalg.norm(board[i][:, :2].mean(axis=0)))
    moved = [p.copy() for p in board]
    centre = moved[k][:, :2].mean(axis=0)
    moved[k][:, :2] -= 3e-4 * centre / np.linalg.norm(centre)
    with pytest.raises(GeometryError, match=r"three_prong.*gap .* fixed piece \d+ .*below 0.8 x clearance"):
        verify_fmb_asset("three_prong", 0.5, pegs, moved)


def test_gate_rejects_degenerate_pieces_and_volume_mismatch():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float) * 0.01
    good = np.column_stack([np.vstack([square, square]), np.repeat([0.0, 0.01], 4)])
    flat = good.copy()
    flat[4:, 2] = 1e-7
    with pytest.raises(GeometryError, match="piece 1 is degenerate"):
        check_pieces("box", [good, flat], 1e-6)
    with pytest.raises(GeometryError, match="volume"):
        check_pieces("box", [good], 2e-6)


def test_hole_clearance_is_exact():
    pegs = peg_pieces("hexagon")
    board = board_pieces("hexagon", 1.0)
    t = np.eye(4)
    t[2, 3] = -fmb.GOAL_DEPTH * 1e-3
    assert min_distance(pegs, board, t).distance == pytest.approx(1e-3, abs=1e-6)


def test_rebuild_is_byte_identical(tmp_path):
    build_fmb_assets(tmp_path, pegs=("three_prong", "round"), clearances_mm=(0.5,))
    for name in ("three_prong", "round"):
        files = ["peg.json", board_file_name(0.5), "peg.obj", "board.obj"]
        assert_rebuild_matches(assets_dir() / "fmb" / name, tmp_path / name, files)


def test_unshipped_clearance_is_built_and_gated_in_memory():
    asset = load_fmb_asset("arch", 0.7e-3)
    assert asset.clearance == pytest.approx(0.7e-3)
    assert asset.meta["clearance"] == pytest.approx(0.7e-3)


def test_unknown_peg_is_a_clear_error():
    with pytest.raises(ValueError, match="peg 'hex' is not one of: rectangle, round, oval"):
        load_fmb_asset("hex", DEFAULT_CLEARANCE_M)


@pytest.mark.parametrize("name", fmb.PEG_NAMES)
def test_shipped_paper_boards_pass_the_gate(name):
    preset = fmb.PRESETS["paper"]
    asset = load_fmb_asset(name, preset.clearance_mm * 1e-3, preset.chamfer_mm * 1e-3)
    report = verify_fmb_asset(name, preset.clearance_mm, asset.peg_pieces, asset.board_pieces, preset.chamfer_mm)
    assert report["min_gap_mm"] == pytest.approx(preset.clearance_mm, abs=2e-5)  # 32-gons: 5 nm of facet error
    assert asset.meta["chamfer"] == pytest.approx(preset.chamfer_mm * 1e-3)
    assert (assets_dir() / "fmb" / name / board_file_name(preset.clearance_mm, preset.chamfer_mm)).is_file()


def test_the_chamfer_catches_a_peg_that_a_sharp_edge_stops():
    """A peg 1.5 mm off the axis with its tip 0.9 mm below the top face: clear of the chamfered board (it is over the
    bevel, which will push it in), inside the sharp board's top face."""
    pegs = peg_pieces("hexagon")
    pose = np.eye(4)
    pose[:3, 3] = [0.0015, 0.0, -0.0009]
    chamfered = board_pieces("hexagon", 0.5, 2.0)
    assert min_distance(pegs, chamfered, pose).distance > 1e-5
    assert min_distance(pegs, board_pieces("hexagon", 0.5), pose).distance <= 0.0
    pose[2, 3] = -0.0015  # deeper at the same offset: the peg is in the bevel (it sits at about -1.2 mm there)
    assert min_distance(pegs, chamfered, pose).distance <= 0.0


def test_a_chamfer_too_wide_for_the_hole_is_a_clear_error():
    with pytest.raises(ValueError, match="chamfer is too wide for the board: it leaves < 1 mm of rim"):
        fmb.chamfer_profile("round", 0.5, 25.0)
    with pytest.raises(ValueError, match=r"chamfer must be in \(0, 30.0\) mm"):
        fmb.chamfer_profile("round", 0.5, 0.0)
