"""Building blocks of the benchmark assemblies: parts as unions of extruded 2D regions (prisms), in millimetres.

A part is a list of :class:`Prism`; each prism is a 2D region (a manifold3d ``CrossSection`` that may have holes)
extruded along a world axis. That makes the exact collision pieces free: each prism's region goes through the exact
convex decomposition (:func:`mani_assembly.geometry.extrude_region`), so a hole keeps its clearance to the micron.
Joints name the section of a part that goes into another part, so the build can check the clearance of every joint.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from manifold3d import CrossSection, JoinType, Manifold, OpType

from mani_assembly.cad import DEFAULT_CLEARANCE_M
from mani_assembly.geometry import extrude_region, transform_points

CLEARANCE_MM = DEFAULT_CLEARANCE_M * 1000.0
CIRCLE_SEGMENTS = 32

# Proper rotations taking a prism's local frame (region in local x-y, extrusion along local z) to the world frame.
# axis "x": local (u, v, w) -> world (w, u, v), region coordinates (y, z).
# axis "y": local (u, v, w) -> world (-u, w, v); the region is mirrored in u first, so region coordinates are (x, z).
_AXIS_FRAMES = {
    "z": np.eye(3),
    "x": np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    "y": np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]),
}


@dataclass(frozen=True)
class Prism:
    """A 2D region (mm) extruded along a world ``axis`` from ``lo`` to ``hi`` (mm).

    Region coordinates: axis "z" -> (x, y); axis "x" -> (y, z); axis "y" -> (x, z).
    """

    region: CrossSection
    axis: str
    lo: float
    hi: float

    def _local(self) -> tuple[CrossSection, np.ndarray]:
        if self.axis not in _AXIS_FRAMES:
            raise ValueError(f"prism axis {self.axis!r} is not one of: x, y, z")
        region = self.region.mirror([1.0, 0.0]) if self.axis == "y" else self.region
        return region, _AXIS_FRAMES[self.axis]

    def manifold(self) -> Manifold:
        region, rot = self._local()
        solid = Manifold.extrude(region, self.hi - self.lo).translate([0.0, 0.0, self.lo])
        return solid.transform(np.column_stack([rot, np.zeros(3)]))

    def pieces(self) -> list[np.ndarray]:
        region, rot = self._local()
        matrix = np.eye(4)
        matrix[:3, :3] = rot
        return [transform_points(p, matrix) for p in extrude_region(region, self.lo, self.hi)]


@dataclass(frozen=True)
class Part:
    """A rigid part: a name, its prisms (assembled pose, mm) and a display colour."""

    name: str
    prisms: tuple[Prism, ...]
    color: tuple[float, float, float]


@dataclass(frozen=True)
class Joint:
    """``section`` (prism indices of ``part``) sits inside ``other`` with the joint clearance on every side."""

    part: str
    section: tuple[int, ...]
    other: str


@dataclass(frozen=True)
class Assembly:
    """An assembly in its assembled pose (mm): its parts, its joints and a one-line description."""

    name: str
    description: str
    parts: tuple[Part, ...]
    joints: tuple[Joint, ...] = field(default_factory=tuple)


def part_manifold(part: Part) -> Manifold:
    """The part's solid (mm): the union of its prisms."""
    return Manifold.batch_boolean([p.manifold() for p in part.prisms], OpType.Add)


def part_pieces(part: Part) -> list[np.ndarray]:
    """The part's exact convex pieces (mm): the exact decomposition of every prism's region, extruded."""
    return [piece for prism in part.prisms for piece in prism.pieces()]


# --- 2D shapes (mm) -------------------------------------------------------------------------------------------


def rect(cx: float, cy: float, w: float, h: float) -> CrossSection:
    """Axis-aligned rectangle centred at ``(cx, cy)``, ``w`` x ``h``."""
    return CrossSection.square([w, h], center=True).translate([cx, cy])


def polygon(points: list[tuple[float, float]] | np.ndarray) -> CrossSection:
    return CrossSection([np.asarray(points, dtype=np.float64)])


def ngon(cx: float, cy: float, r: float, n: int, phase: float = 0.0) -> CrossSection:
    """Regular ``n``-gon with vertices at radius ``r``."""
    a = phase + 2.0 * np.pi * np.arange(n) / n
    return polygon(np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)]))


def disk(cx: float, cy: float, r: float) -> CrossSection:
    """A solid round section: 32-gon with vertices on radius ``r`` (a peg)."""
    return ngon(cx, cy, r, CIRCLE_SEGMENTS)


def bore(cx: float, cy: float, r: float) -> CrossSection:
    """A round hole of radius ``r`` plus the clearance, circumscribed so that every edge keeps the clearance."""
    return ngon(cx, cy, (r + CLEARANCE_MM) / np.cos(np.pi / CIRCLE_SEGMENTS), CIRCLE_SEGMENTS)


def clearance_hole(section: CrossSection) -> CrossSection:
    """The hole for a polygonal peg section: offset outward by the clearance with mitred (exact) corners."""
    return section.offset(CLEARANCE_MM, JoinType.Miter, miter_limit=10.0)


def cross_shape(cx: float, cy: float, length: float, width: float) -> CrossSection:
    return rect(cx, cy, length, width) + rect(cx, cy, width, length)
