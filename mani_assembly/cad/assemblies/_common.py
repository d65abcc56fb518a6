"""Building blocks of the benchmark assemblies: parts as unions of extruded 2D regions (prisms), in millimetres.

A part is a list of :class:`Prism`; each prism is a 2D region (a manifold3d ``CrossSection`` that may have holes)
extruded along a world axis. That makes the exact collision pieces free: each prism's region goes through the exact
convex decomposition (:func:`mani_assembly.geometry.extrude_region`), so a hole keeps its clearance to the micron.
Joints name the section of a part that goes into another part and the way it goes in, so the build can check the
clearance of every joint and, for the ``paper`` preset, bevel the opening of every joint's hole with a lead-in chamfer
(:func:`joint_lead_ins`, the same 45 deg bevel as the FMB boards, :mod:`mani_assembly.geometry.lead_in`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from manifold3d import CrossSection, JoinType, Manifold, OpType

from mani_assembly.cad import DEFAULT_CLEARANCE_M
from mani_assembly.geometry import GeometryError, extrude_region, transform_points
from mani_assembly.geometry.lead_in import ccw_polygon, lead_in_air, lead_in_contour, lead_in_wedges

CLEARANCE_MM = DEFAULT_CLEARANCE_M * 1000.0
COUNT_WORDS = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}
CIRCLE_SEGMENTS = 32
LEAD_IN_MIN_RIM_MM = 1.0
"""Least material a lead-in may leave between its opening and any other edge of the region (mm)."""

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

    def holes(self) -> list[np.ndarray]:
        """The region's holes as counter-clockwise contours ``(N, 2)``, in the prism's local frame (the region as
        extruded: mirrored for axis "y"); a :class:`LeadIn` names one by its index here."""
        region, _ = self._local()
        return [ccw_polygon(c) for c in region.to_polygons() if _signed_area(np.asarray(c)) < 0]

    def _lead_in_cuts(self, lead_ins: Sequence[LeadIn]) -> list[tuple[str, float, np.ndarray, np.ndarray]]:
        """``(end, chamfer, hole, opening)`` of each lead-in, checked to fit the prism (mm, local frame)."""
        if not lead_ins:
            return []
        region, _ = self._local()
        holes = self.holes()
        widths = {end: {lead.chamfer for lead in lead_ins if lead.end == end} for end in ("lo", "hi")}
        if any(len(w) > 1 for w in widths.values()):
            raise GeometryError(f"lead-ins {list(lead_ins)}: the lead-ins at one end of a prism share one width")
        if sum(max(w, default=0.0) for w in widths.values()) >= self.hi - self.lo:
            raise GeometryError(f"lead-ins {list(lead_ins)} do not fit a {self.hi - self.lo} mm long prism")
        cuts = []
        for lead in lead_ins:
            if lead.end not in ("lo", "hi") or not 0 <= lead.hole < len(holes) or lead.chamfer <= 0:
                raise GeometryError(
                    f"lead-in {lead}: the prism has ends lo, hi and holes 0..{len(holes) - 1}; the width is > 0"
                )
            hole = holes[lead.hole]
            opening = lead_in_contour(hole, lead.chamfer)
            around = CrossSection([opening]).offset(LEAD_IN_MIN_RIM_MM, JoinType.Miter, miter_limit=10.0)
            if (around - (region + CrossSection([hole]))).area() > 1e-6:
                raise GeometryError(
                    f"lead-in {lead}: it leaves less than {LEAD_IN_MIN_RIM_MM} mm of material to the region's other "
                    "edges"
                )
            cuts.append((lead.end, lead.chamfer, hole, opening))
        return cuts

    def manifold(self, lead_ins: Sequence[LeadIn] = ()) -> Manifold:
        """The prism's solid (mm, world frame), its holes bevelled by ``lead_ins``: the air
        above each bevel is cut away, independently of :meth:`pieces`, so comparing their volumes checks both."""
        region, rot = self._local()
        solid = Manifold.extrude(region, self.hi - self.lo).translate([0.0, 0.0, self.lo])
        air = [
            Manifold.hull_points(_face_to_local(points, end, self.lo, self.hi))
            for end, chamfer, hole, opening in self._lead_in_cuts(lead_ins)
            for points in lead_in_air(hole, opening, chamfer)
        ]
        if air:
            solid = solid - Manifold.batch_boolean(air, OpType.Add)
        return solid.transform(np.column_stack([rot, np.zeros(3)]))

    def pieces(self, lead_ins: Sequence[LeadIn] = ()) -> list[np.ndarray]:
        """Exact convex pieces (mm, world frame): the region extruded; with ``lead_ins``, the chamfer's depth next to
        each bevelled end is the region minus the openings plus one wedge under every bevel."""
        region, rot = self._local()
        cuts = self._lead_in_cuts(lead_ins)
        depth = {end: max((c for e, c, _, _ in cuts if e == end), default=0.0) for end in ("lo", "hi")}
        lo, hi = self.lo + depth["lo"], self.hi - depth["hi"]
        local = extrude_region(region, lo, hi)
        for end in ("lo", "hi"):
            at_end = [(chamfer, hole, opening) for e, chamfer, hole, opening in cuts if e == end]
            if not at_end:
                continue
            slab = region - CrossSection.batch_boolean([CrossSection([o]) for _, _, o in at_end], OpType.Add)
            z0, z1 = (self.lo, lo) if end == "lo" else (hi, self.hi)
            local += extrude_region(slab, z0, z1)
            local += [
                _face_to_local(wedge, end, self.lo, self.hi)
                for chamfer, hole, opening in at_end
                for wedge in lead_in_wedges(hole, opening, chamfer)
            ]
        matrix = np.eye(4)
        matrix[:3, :3] = rot
        return [transform_points(p, matrix) for p in local]


@dataclass(frozen=True)
class LeadIn:
    """A lead-in chamfer ``chamfer`` mm wide on hole ``hole`` (an index of :meth:`Prism.holes`) of a part's prism
    ``prism``, at the prism's ``end`` ("lo" or "hi" along its axis): the side from which the joint's part comes in."""

    prism: int
    hole: int
    end: str
    chamfer: float


def _signed_area(points: np.ndarray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _face_to_local(points: np.ndarray, end: str, lo: float, hi: float) -> np.ndarray:
    """Points from the lead-in frame (face at z = 0, material below) to a prism's local frame at its ``end``."""
    out = np.array(points, dtype=np.float64)
    out[:, 2] = hi + out[:, 2] if end == "hi" else lo - out[:, 2]
    return out


@dataclass(frozen=True)
class Part:
    """A rigid part: a name, its prisms (assembled pose, mm) and a display colour."""

    name: str
    prisms: tuple[Prism, ...]
    color: tuple[float, float, float]


_AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class Joint:
    """``section`` (prism indices of ``part``) sits inside ``other`` with the joint clearance on every side; the part
    goes in moving along ``insert_along`` relative to ``other`` ("+x", "-z", ...: the way it enters the hole)."""

    part: str
    section: tuple[int, ...]
    other: str
    insert_along: str

    @property
    def direction(self) -> np.ndarray:
        """``insert_along`` as a unit vector (assembly frame)."""
        sign, axis = self.insert_along[:1], self.insert_along[1:]
        if sign not in ("+", "-") or axis not in _AXES:
            raise ValueError(
                f"joint {self.part} in {self.other}: insert_along {self.insert_along!r} is not +x, -x, ..."
            )
        out = np.zeros(3)
        out[_AXES[axis]] = 1.0 if sign == "+" else -1.0
        return out


@dataclass(frozen=True)
class Assembly:
    """An assembly in its assembled pose (mm): its parts, its joints and a one-line description."""

    name: str
    description: str
    parts: tuple[Part, ...]
    joints: tuple[Joint, ...] = field(default_factory=tuple)


def part_manifold(part: Part, lead_ins: Sequence[LeadIn] = ()) -> Manifold:
    """The part's solid (mm): the union of its prisms, with the ``lead_ins`` of :func:`joint_lead_ins` if any."""
    return Manifold.batch_boolean(
        [p.manifold([lead for lead in lead_ins if lead.prism == k]) for k, p in enumerate(part.prisms)], OpType.Add
    )


def part_pieces(part: Part, lead_ins: Sequence[LeadIn] = ()) -> list[np.ndarray]:
    """The part's exact convex pieces (mm): the exact decomposition of every prism's region, extruded (and bevelled
    by ``lead_ins``)."""
    return [
        piece
        for k, prism in enumerate(part.prisms)
        for piece in prism.pieces([lead for lead in lead_ins if lead.prism == k])
    ]


LEAD_IN_STEP_MM = 0.5
"""A lead-in too wide for its wall is narrowed in steps of this (mm) until it leaves :data:`LEAD_IN_MIN_RIM_MM`."""


def joint_lead_ins(spec: Assembly, chamfer: float) -> dict[str, tuple[LeadIn, ...]]:
    """A ``chamfer`` mm lead-in where each joint's hole opens towards its incoming part, per part (mm).

    A joint's holes are the holes of ``other``'s prisms along the section's axis that contain the centre of a section
    prism and overlap it along the axis; the opening is the end of the first of them that the part meets (an inner
    face between two stacked prisms of ``other`` is not an opening). Where the wall is too thin for ``chamfer``, the
    lead-ins at that end of that prism are narrowed by :data:`LEAD_IN_STEP_MM` until they fit, as a designer would
    bevel a thin wall less. Raises ``GeometryError`` for a joint with no hole, or a wall too thin for any lead-in.
    """
    parts = {p.name: p for p in spec.parts}
    openings: dict[tuple[str, int, str], set[int]] = {}
    for joint in spec.joints:
        section = [parts[joint.part].prisms[k] for k in joint.section]
        axis = section[0].axis
        along = float(joint.direction[_AXES[axis]])
        if any(p.axis != axis for p in section) or along == 0.0:
            raise GeometryError(
                f"{spec.name}: joint {joint.part} in {joint.other}: goes in along {joint.insert_along}, "
                f"its section's prisms run along {[p.axis for p in section]}"
            )
        for prism in section:
            k, hole, end = _opening(spec, joint, prism, along)
            openings.setdefault((joint.other, k, end), set()).add(hole)
    out: dict[str, list[LeadIn]] = {}
    for (name, k, end), holes in sorted(openings.items()):
        prism, width = parts[name].prisms[k], chamfer
        while True:
            leads = [LeadIn(k, h, end, width) for h in sorted(holes)]
            others = [lead for lead in out.get(name, []) if lead.prism == k]
            try:
                prism.pieces(others + leads)
                break
            except (GeometryError, ValueError) as err:
                width -= LEAD_IN_STEP_MM
                if width < LEAD_IN_STEP_MM - 1e-9:
                    raise GeometryError(
                        f"{spec.name}/{name} prism {k}: no lead-in fits at its {end} end: {err}"
                    ) from None
        out.setdefault(name, []).extend(leads)
    return {name: tuple(leads) for name, leads in out.items()}


def _opening(spec: Assembly, joint: Joint, section: Prism, along: float) -> tuple[int, int, str]:
    """``(prism, hole, end)`` of the hole of ``joint.other`` that holds one prism of the joint's section."""
    centre = np.asarray(section.region.bounds()).reshape(2, 2).mean(axis=0)
    local = centre * (-1.0, 1.0) if section.axis == "y" else centre  # the local region is mirrored in u for "y"
    found = [
        (k, h, prism)
        for k, prism in enumerate(next(p for p in spec.parts if p.name == joint.other).prisms)
        if prism.axis == section.axis and prism.hi > section.lo and prism.lo < section.hi
        for h, hole in enumerate(prism.holes())
        if _inside(hole, local)
    ]
    if not found:
        raise GeometryError(f"{spec.name}: joint {joint.part} in {joint.other}: no hole of {joint.other} holds it")
    # moving along +axis, the part meets the lowest end first; along -axis, the highest
    k, h, _ = min(found, key=lambda f: f[2].lo) if along > 0 else max(found, key=lambda f: f[2].hi)
    return k, h, "lo" if along > 0 else "hi"


def _inside(polygon: np.ndarray, point: np.ndarray) -> bool:
    """Whether ``point`` lies inside the polygon ``(N, 2)`` (even-odd ray casting)."""
    x, y = float(point[0]), float(point[1])
    inside = False
    for (x0, y0), (x1, y1) in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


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


def bore(cx: float, cy: float, r: float, clearance: float = CLEARANCE_MM) -> CrossSection:
    """A round hole of radius ``r`` plus the clearance, circumscribed so that every edge keeps the clearance; with no
    clearance, the pin's own polygon (:func:`disk`), so that the mating faces coincide, as CAD draws them."""
    if clearance == 0:
        return disk(cx, cy, r)
    return ngon(cx, cy, (r + clearance) / np.cos(np.pi / CIRCLE_SEGMENTS), CIRCLE_SEGMENTS)


def clearance_hole(section: CrossSection, clearance: float = CLEARANCE_MM) -> CrossSection:
    """The hole for a polygonal peg section: offset outward by the clearance with mitred (exact) corners."""
    return section.offset(clearance, JoinType.Miter, miter_limit=10.0)


def cross_shape(cx: float, cy: float, length: float, width: float) -> CrossSection:
    return rect(cx, cy, length, width) + rect(cx, cy, width, length)


# --- family parameters ------------------------------------------------------------------------------------------


def draw_mm(rng: np.random.Generator, lo: float, hi: float, step: float = 0.5) -> float:
    """A dimension drawn uniformly from ``[lo, hi]`` on a ``step`` mm grid, so sampled variants read as designed."""
    return float(lo + step * rng.integers(0, int(round((hi - lo) / step)) + 1))


def draw_clearance(rng: np.random.Generator) -> float:
    """A joint clearance per side (mm) from the default up to 1.6x it: never tighter than the gate's clearance."""
    return draw_mm(rng, CLEARANCE_MM, 1.6 * CLEARANCE_MM, 0.05)
