"""The 8 FMB pegs and their boards, drawn procedurally (manifold3d CrossSection -> extrude).

Frames (all right-handed, metres in files, millimetres inside this module):
- peg: origin at the centre of the tip face, +z along the peg axis from tip to top, the profile in the xy plane.
- board: origin at the centre of the hole's opening on the top face, +z out of the board; the block spans
  ``z in [-BOARD_THICKNESS, 0]`` and the blind hole ``z in [-HOLE_DEPTH, 0]``. Insertion direction: board -z.
- goal: the peg pose in the board frame when fully inserted, tip ``GOAL_DEPTH`` below the opening, axes aligned.

Dimensions (mm; cross-sections within 20-40 mm so a Panda hand, 80 mm stroke, can hold them):

| peg | profile | across (x by y) |
|---|---|---|
| rectangle | 24 x 36 rectangle | 24 x 36 |
| round | circle r 15 (32-gon) | 30 x 30 |
| oval | ellipse 36 x 24 (32-gon) | 36 x 24 |
| hexagon | regular, 30 across flats, corners on +-x | 34.6 x 30 |
| arch | 30 x 15 rectangle + half-disc r 15 | 30 x 30 |
| square_circle | 22 x 22 square + circle r 11 beside it (keyhole) | 35 x 22 |
| double_square | two 18 x 18 squares offset by (12, 12) | 30 x 30 |
| three_prong | disc r 10 (32-gon) + 3 prongs 8 wide to r 19, 120 deg apart | 36.5 x 33.5 |

Every peg is ``PEG_LENGTH`` = 60 mm long; every board is 80 x 80 x 40 mm with a 30 mm deep hole whose profile is the
peg profile offset outwards by the clearance (miter joins: the gap is exactly the clearance everywhere).

A board may have a 45 deg lead-in chamfer of width ``chamfer_mm`` around the hole's opening: every wall of the hole
is bevelled by a plane through the wall's edge at depth ``chamfer_mm`` and the same edge moved ``chamfer_mm`` outwards
on the top face (:func:`chamfer_profile`, the shared :mod:`mani_assembly.geometry.lead_in`). The named presets
(:data:`PRESETS`) fix clearance and chamfer together.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
from manifold3d import CrossSection, JoinType, Manifold, OpType

from mani_assembly.geometry.lead_in import ccw_polygon, lead_in_air, lead_in_contour, miter_offset

PEG_NAMES: tuple[str, ...] = (
    "rectangle",
    "round",
    "oval",
    "hexagon",
    "arch",
    "square_circle",
    "double_square",
    "three_prong",
)

PEG_LENGTH = 60.0  # mm
BOARD_SIZE = 80.0  # mm, square side
BOARD_THICKNESS = 40.0  # mm
HOLE_DEPTH = 30.0  # mm
GOAL_DEPTH = 25.0  # mm: tip depth below the opening when fully inserted (5 mm above the hole bottom)
GRASP_HEIGHT = 45.0  # mm: the nominal grasp point on the peg axis, measured from the tip (15 mm below the top)
CIRCLE_SEGMENTS = 32
SIMPLIFY_EPSILON = 0.002  # mm


def _regular_polygon(n: int, circumradius: float, phase: float = 0.0) -> CrossSection:
    angles = phase + 2.0 * np.pi * np.arange(n) / n
    return CrossSection([np.column_stack([circumradius * np.cos(angles), circumradius * np.sin(angles)])])


def _rect(width: float, height: float, cx: float = 0.0, cy: float = 0.0) -> CrossSection:
    return CrossSection.square((width, height), center=True).translate((cx, cy))


def _centred(section: CrossSection) -> CrossSection:
    x0, y0, x1, y1 = section.bounds()
    return section.translate((-(x0 + x1) / 2.0, -(y0 + y1) / 2.0))


def peg_profile(name: str) -> CrossSection:
    """The 2D profile (mm) of an FMB peg, centred on its bounding box."""
    if name == "rectangle":
        return _rect(24.0, 36.0)
    if name == "round":
        return _regular_polygon(CIRCLE_SEGMENTS, 15.0)
    if name == "oval":
        return _regular_polygon(CIRCLE_SEGMENTS, 1.0).scale((18.0, 12.0))
    if name == "hexagon":
        return _regular_polygon(6, 15.0 / np.cos(np.pi / 6.0))
    if name == "arch":
        half_disc = _regular_polygon(CIRCLE_SEGMENTS, 15.0) - _rect(40.0, 20.0, 0.0, -10.0)
        return _centred(_rect(30.0, 15.0, 0.0, -7.5) + half_disc)
    if name == "square_circle":
        return _centred(_rect(22.0, 22.0, -5.0, 0.0) + _regular_polygon(CIRCLE_SEGMENTS, 11.0).translate((8.0, 0.0)))
    if name == "double_square":
        return _centred(_rect(18.0, 18.0, -6.0, -6.0) + _rect(18.0, 18.0, 6.0, 6.0))
    if name == "three_prong":
        section = _regular_polygon(32, 10.0)
        for angle in (90.0, 210.0, 330.0):
            section = section + CrossSection.square((8.0, 19.0)).translate((-4.0, 0.0)).rotate(angle - 90.0)
        return _centred(section)
    raise ValueError(f"peg {name!r} is not one of: {', '.join(PEG_NAMES)}")


def hole_profile(name: str, clearance_mm: float) -> CrossSection:
    """The hole profile (mm): the peg profile offset outwards by ``clearance_mm`` per side."""
    if clearance_mm <= 0:
        raise ValueError(f"clearance must be positive, got {clearance_mm} mm")
    # Simplify by 2 um: the offset leaves nearly collinear vertices that would become sliver pieces (< 10 um thick).
    return peg_profile(name).offset(clearance_mm, JoinType.Miter, 2.0).simplify(SIMPLIFY_EPSILON)


def board_region(name: str, clearance_mm: float) -> CrossSection:
    """The board's top face (mm): the square minus the hole."""
    return CrossSection.square((BOARD_SIZE, BOARD_SIZE), center=True) - hole_profile(name, clearance_mm)


def hole_polygon(name: str, clearance_mm: float) -> np.ndarray:
    """The hole's boundary ``(N, 2)`` (mm), counter-clockwise: the one contour of :func:`hole_profile`."""
    contours = hole_profile(name, clearance_mm).to_polygons()
    if len(contours) != 1:
        raise ValueError(f"peg {name!r}: the hole has {len(contours)} contours, expected 1")
    return ccw_polygon(contours[0])


def chamfer_profile(name: str, clearance_mm: float, chamfer_mm: float) -> np.ndarray:
    """The hole's contour on the top face of a chamfered board (mm, ``(N, 2)``, vertex ``i`` above hole vertex ``i``):
    :func:`mani_assembly.geometry.lead_in.lead_in_contour` of the hole, checked against the board's depth and rim."""
    if not 0.0 < chamfer_mm < HOLE_DEPTH:
        raise ValueError(f"chamfer must be in (0, {HOLE_DEPTH}) mm (the hole's depth), got {chamfer_mm}")
    hole = hole_polygon(name, clearance_mm)
    if np.abs(miter_offset(hole, chamfer_mm)).max() > BOARD_SIZE / 2.0 - 1.0:
        raise ValueError(f"peg {name!r}: a {chamfer_mm} mm chamfer is too wide for the board: it leaves < 1 mm of rim")
    try:
        return lead_in_contour(hole, chamfer_mm)
    except ValueError as err:
        raise ValueError(f"peg {name!r}: {err}") from None


def peg_solid(name: str) -> Manifold:
    """The peg solid (mm, peg frame)."""
    return Manifold.extrude(peg_profile(name), PEG_LENGTH)


def board_solid(name: str, clearance_mm: float, chamfer_mm: float = 0.0) -> Manifold:
    """The board solid (mm, board frame): block minus the blind hole, minus the lead-in chamfer if any.

    The chamfer is cut as the air above each bevel (one convex prism per hole edge), independently of the material
    pieces of ``fmb_assets.board_pieces``, so comparing their volumes checks both.
    """
    block = Manifold.cube((BOARD_SIZE, BOARD_SIZE, BOARD_THICKNESS), center=False).translate(
        (-BOARD_SIZE / 2.0, -BOARD_SIZE / 2.0, -BOARD_THICKNESS)
    )
    hole = Manifold.extrude(hole_profile(name, clearance_mm), HOLE_DEPTH + 1.0).translate((0.0, 0.0, -HOLE_DEPTH))
    if chamfer_mm <= 0.0:
        return block - hole
    bottom, top = hole_polygon(name, clearance_mm), chamfer_profile(name, clearance_mm, chamfer_mm)
    air = [Manifold.hull_points(points) for points in lead_in_air(bottom, top, chamfer_mm)]
    return block - hole - Manifold.batch_boolean(air, OpType.Add)


@dataclass(frozen=True)
class BoardPreset:
    """A named board geometry: per-side clearance and lead-in chamfer width (mm), and why these values."""

    clearance_mm: float
    chamfer_mm: float
    why: str


PRESETS = MappingProxyType(
    {
        "hard": BoardPreset(
            0.5,
            0.0,
            "0.5 mm per side and a sharp edge: only an error below the clearance enters (docs/physics.md)",
        ),
        "paper": BoardPreset(
            0.5,
            2.0,
            "a 3D-printed FMB-style board: 0.5 mm per side (an FDM sliding fit) and a 2 mm x 45 deg lead-in, the "
            "usual bevel of a printed hole, which catches errors up to 2.5 mm (docs/physics.md)",
        ),
    }
)
"""Board presets by name; ``FMBPegInsert-v1(preset=...)``, ``mani-assembly evaluate --preset``."""


@dataclass(frozen=True)
class PegDims:
    """Measured sizes of one peg (mm), for the docs and for grasp limits."""

    name: str
    width_x: float
    width_y: float
    area: float
    convex: bool


def peg_dims(name: str) -> PegDims:
    section = peg_profile(name)
    x0, y0, x1, y1 = section.bounds()
    area = section.area()
    return PegDims(name, x1 - x0, y1 - y0, area, bool(abs(section.hull().area() - area) < 1e-6 * area))
