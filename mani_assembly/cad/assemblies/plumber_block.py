"""Plumber's block (5 parts): a base with a half-bore, a shaft, a cap with the other half-bore and two bolts through
the cap flanges into the base (top-down). The shaft can drop in before the cap or slide in along x after it (a side
insertion): both orders are valid, the planner picks one.

:class:`Params` gives the family: 2 or 4 bolts, the shaft's radius and length, the block's length and heights, the
bolt radius and the clearance. The defaults are the shipped assembly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mani_assembly.cad.assemblies._common import (
    CLEARANCE_MM,
    Assembly,
    Joint,
    Part,
    Prism,
    bore,
    disk,
    draw_clearance,
    draw_mm,
    rect,
)


@dataclass(frozen=True)
class Params:
    """The plumber block's dimensions (mm) and choices."""

    bolts: int = 2
    axis_z: float = 30.0  # the shaft's axis, the base/cap split
    shaft_radius: float = 10.0
    shaft_length: float = 100.0
    length: float = 40.0  # the block along the shaft
    cap_height: float = 15.0  # the cap's top above the axis
    bolt_radius: float = 4.0
    clearance: float = CLEARANCE_MM

    @classmethod
    def sample(cls, rng: np.random.Generator) -> Params:
        """Two bolts of at least 3.5 mm, the axis at least 30 mm up. Of the variants tried before this range, both
        four-bolt ones failed to plan (no dual-arm regrasp of the base in one, a bolt out of its evaluation budget in
        the other), four of the six two-bolt ones with 3 mm bolts or the axis below 30 mm failed (no inserting grasp
        on a bolt head that clears the cap, or no holding grasp on the block), and the three others planned. In this
        range 11 of the release's 18 planned. A four-bolt block is drawn by hand (``bolts=4``)."""
        shaft_radius = draw_mm(rng, 8.0, 12.0)
        return cls(
            bolts=2,
            axis_z=draw_mm(rng, max(30.0, shaft_radius + 15.0), 35.0),
            shaft_radius=shaft_radius,
            shaft_length=draw_mm(rng, 85.0, 110.0),
            length=draw_mm(rng, 36.0, 48.0),
            cap_height=draw_mm(rng, shaft_radius + 4.0, shaft_radius + 8.0),
            bolt_radius=draw_mm(rng, 3.5, 4.5),
            clearance=draw_clearance(rng),
        )

    @property
    def core_half_width(self) -> float:
        """Half the block's core across the shaft: the shaft bore plus a wall (20 mm at the defaults)."""
        return self.shaft_radius + 10.0

    @property
    def bolt_y(self) -> float:
        """The flanges' centre line: each flange is 20 mm wide, just outside the core."""
        return self.core_half_width + 10.0


def _bolts(p: Params) -> dict[str, tuple[float, float]]:
    y = p.bolt_y
    if p.bolts == 2:
        return {"bolt_left": (0.0, -y), "bolt_right": (0.0, y)}
    if p.bolts == 4:
        x = p.length / 4.0
        return {
            f"bolt_{side}_{end}": (sx * x, sy * y)
            for side, sy in (("left", -1.0), ("right", 1.0))
            for end, sx in (("front", 1.0), ("back", -1.0))
        }
    raise ValueError(f"plumber_block: {p.bolts} bolts; the family has 2 or 4")


def _half(name: str, z0: float, z1: float, p: Params, color: tuple[float, float, float]) -> Part:
    zc, w = 0.5 * (z0 + z1), 2.0 * p.core_half_width
    core = rect(0.0, zc, w, z1 - z0) - bore(0.0, p.axis_z, p.shaft_radius, p.clearance)  # (y, z), along x
    prisms = [Prism(core, "x", -p.length / 2, p.length / 2)]
    bolts = _bolts(p)
    for y in sorted({y for _, y in bolts.values()}):
        flange = rect(0.0, y, p.length, 20.0)  # region in (x, y)
        for bx, by in bolts.values():
            if by == y:
                flange = flange - bore(bx, by, p.bolt_radius, p.clearance)
        prisms.append(Prism(flange, "z", z0, z1))
    return Part(name, tuple(prisms), color)


def _bolt(name: str, x: float, y: float, p: Params) -> Part:
    top = p.axis_z + p.cap_height
    return Part(
        name,
        (Prism(disk(x, y, p.bolt_radius), "z", 6.0, top), Prism(disk(x, y, 2.0 * p.bolt_radius), "z", top, top + 7.0)),
        (0.6, 0.6, 0.65),
    )


def assembly(params: Params | None = None, name: str = "plumber_block") -> Assembly:
    p = params or Params()
    bolts = _bolts(p)
    return Assembly(
        name=name,
        description="plumber's block: base and cap around a shaft, "
        f"{'two' if p.bolts == 2 else 'four'} bolts through the flanges",
        parts=(
            _half("base", 0.0, p.axis_z, p, (0.3, 0.4, 0.6)),
            Part(
                "shaft",
                (Prism(disk(0.0, p.axis_z, p.shaft_radius), "x", -p.shaft_length / 2, p.shaft_length / 2),),
                (0.75, 0.75, 0.7),
            ),
            _half("cap", p.axis_z, p.axis_z + p.cap_height, p, (0.35, 0.55, 0.75)),
            *(_bolt(bolt, x, y, p) for bolt, (x, y) in bolts.items()),
        ),
        joints=(
            *(Joint(bolt, (0,), "cap", "-z") for bolt in bolts),
            *(Joint(bolt, (0,), "base", "-z") for bolt in bolts),
        ),
    )
