"""Stool (5 parts): a seat, three legs pegged into it (top-down when the stool is upside down) and a stretcher bar
pushed sideways (+x) through two of the legs.

Order constraints: the stretcher needs both front legs in place, and pins them (they cannot leave before it goes).
The legs hang from the seat when the stool stands upright, so the planner must turn the assembly over.

The right front leg's cross hole locates the stretcher; the left one's clears it, with two clearances. With one, the
stretcher, seated 0.6-1.3 mm and 0.6-0.9 deg off in the right leg's 25 mm hole under the 4 mm / 4 deg error, met the
left leg's hole 80-130 mm further on, and the left leg stalled 1-3 mm in in every rollout.

:class:`Params` gives the family: 3 or 4 legs, how far apart they stand, the leg, peg and stretcher radii, the
heights and the clearance. The defaults are the shipped assembly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mani_assembly.cad.assemblies._common import (
    CLEARANCE_MM,
    COUNT_WORDS,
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

LEG_LAYOUTS = {
    3: {"leg_front_left": (-40.0, -20.0), "leg_front_right": (40.0, -20.0), "leg_back": (0.0, 35.0)},
    4: {
        "leg_front_left": (-40.0, -20.0),
        "leg_front_right": (40.0, -20.0),
        "leg_back_left": (-32.0, 30.0),
        "leg_back_right": (32.0, 30.0),
    },
}
"""Leg positions (x, y) at ``spread`` 1; the stretcher joins the two front legs."""


@dataclass(frozen=True)
class Params:
    """The stool's dimensions (mm) and choices."""

    legs: int = 3
    spread: float = 1.0  # scales the leg positions
    seat_radius: float = 62.0
    leg_radius: float = 10.0
    peg_radius: float = 6.0
    height: float = 100.0  # the seat's underside
    stretcher_z: float = 40.0
    stretcher_radius: float = 4.0
    clearance: float = CLEARANCE_MM

    @classmethod
    def sample(cls, rng: np.random.Generator) -> Params:
        legs = int(rng.integers(3, 5))
        spread = draw_mm(rng, 0.85, 1.1, 0.05)
        leg_radius = draw_mm(rng, 8.5, 11.0)
        reach = max(np.hypot(x, y) for x, y in LEG_LAYOUTS[legs].values()) * spread + leg_radius
        return cls(
            legs=legs,
            spread=spread,
            seat_radius=draw_mm(rng, np.ceil(reach) + 2.0, np.ceil(reach) + 8.0),
            leg_radius=leg_radius,
            peg_radius=draw_mm(rng, 4.5, min(7.0, leg_radius - 3.0)),
            height=draw_mm(rng, 85.0, 115.0),
            stretcher_z=draw_mm(rng, 35.0, 50.0),
            stretcher_radius=draw_mm(rng, 3.0, min(5.0, leg_radius - 4.0)),
            clearance=draw_clearance(rng),
        )


def _legs(p: Params) -> dict[str, tuple[float, float]]:
    if p.legs not in LEG_LAYOUTS:
        raise ValueError(f"stool: {p.legs} legs; the family has {sorted(LEG_LAYOUTS)}")
    return {name: (x * p.spread, y * p.spread) for name, (x, y) in LEG_LAYOUTS[p.legs].items()}


def _leg(name: str, x: float, y: float, p: Params) -> Part:
    r, z = p.leg_radius, p.stretcher_z
    prisms = [
        Prism(disk(x, y, r), "z", 0.0, z - r),
        Prism(disk(x, y, r), "z", z + r, p.height),
        Prism(disk(x, y, p.peg_radius), "z", p.height, p.height + 15.0),  # peg into the seat
    ]
    if name.startswith("leg_front"):  # a square joint block with a cross hole along x (region in y-z)
        # the right leg's hole locates the stretcher, the left leg's clears it (two clearances): through two parts,
        # a bar located by both jams where their placements differ by more than one clearance
        clearance = 2 * p.clearance if name == "leg_front_left" else p.clearance
        section = rect(y, z, 2 * r, 2 * r) - bore(y, z, p.stretcher_radius, clearance)
        prisms.insert(1, Prism(section, "x", x - r, x + r))
    else:
        prisms.insert(1, Prism(disk(x, y, r), "z", z - r, z + r))
    return Part(name, tuple(prisms), (0.8, 0.6, 0.35))


def assembly(params: Params | None = None, name: str = "stool") -> Assembly:
    p = params or Params()
    legs = _legs(p)
    seat = disk(0, 0, p.seat_radius)
    for x, y in legs.values():
        seat = seat - bore(x, y, p.peg_radius, p.clearance)
    (left_x, front_y), (right_x, _) = legs["leg_front_left"], legs["leg_front_right"]
    stretcher = Part(
        "stretcher",
        (Prism(disk(front_y, p.stretcher_z, p.stretcher_radius), "x", left_x - 52.0, right_x + 15.0),),
        (0.7, 0.25, 0.2),
    )
    return Assembly(
        name=name,
        description=f"{COUNT_WORDS[p.legs]}-legged stool: seat, {COUNT_WORDS[p.legs]} pegged legs, a stretcher through "
        "the two front legs",
        parts=(
            Part("seat", (Prism(seat, "z", p.height, p.height + 15.0),), (0.45, 0.3, 0.2)),
            *(_leg(leg, x, y, p) for leg, (x, y) in legs.items()),
            stretcher,
        ),
        joints=(
            *(Joint(leg, (3,), "seat", "+z") for leg in legs),
            Joint("stretcher", (0,), "leg_front_left", "-x"),
            Joint("stretcher", (0,), "leg_front_right", "+x"),
        ),
    )
