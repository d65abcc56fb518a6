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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from manifold3d import CrossSection, JoinType, Manifold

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


def peg_solid(name: str) -> Manifold:
    """The peg solid (mm, peg frame)."""
    return Manifold.extrude(peg_profile(name), PEG_LENGTH)


def board_solid(name: str, clearance_mm: float) -> Manifold:
    """The board solid (mm, board frame): block minus the blind hole."""
    block = Manifold.cube((BOARD_SIZE, BOARD_SIZE, BOARD_THICKNESS), center=False).translate(
        (-BOARD_SIZE / 2.0, -BOARD_SIZE / 2.0, -BOARD_THICKNESS)
    )
    hole = Manifold.extrude(hole_profile(name, clearance_mm), HOLE_DEPTH + 1.0).translate((0.0, 0.0, -HOLE_DEPTH))
    return block - hole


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
