"""Toy car (6 parts): a chassis, a cabin pegged on top (top-down, two pegs) and four wheels whose stub axles go
sideways (+y / -y) into the chassis's axle bores.

:class:`Params` gives the family: the chassis's length and width, the wheelbase, the wheel and axle radii, one to
three cabin pegs and the clearance. The defaults are the shipped assembly.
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

AXLE_Z = 18.0
CABIN_PEG_LAYOUTS = {1: (-5.0,), 2: (-15.0, 5.0), 3: (-17.0, -5.0, 7.0)}
"""The cabin pegs' x positions, for each count."""


@dataclass(frozen=True)
class Params:
    """The toy car's dimensions (mm) and choices."""

    length: float = 100.0  # the chassis, end to end
    width: float = 40.0
    wheelbase: float = 70.0  # axle to axle
    wheel_radius: float = 15.0
    axle_radius: float = 4.0
    cabin_pegs: int = 2
    peg_radius: float = 5.0
    clearance: float = CLEARANCE_MM

    @classmethod
    def sample(cls, rng: np.random.Generator) -> Params:
        pegs = int(rng.integers(1, 4))
        length = draw_mm(rng, 100.0 if pegs == 3 else 96.0, 110.0)  # the pegs' bores stay inside the middle block
        return cls(
            length=length,
            width=draw_mm(rng, 36.0, 46.0),
            wheelbase=length - 30.0,
            wheel_radius=draw_mm(rng, 12.0, 17.0),
            axle_radius=draw_mm(rng, 3.0, 4.5),
            cabin_pegs=pegs,
            peg_radius=draw_mm(rng, 4.0, 4.0 if pegs == 3 else 6.0),
            clearance=draw_clearance(rng),
        )


def _wheel(name: str, x: float, side: float, p: Params) -> Part:
    # region in (x, z), extruded along y; side = +1 (right, y > 0) or -1 (left)
    half, c = p.width / 2, p.clearance
    hub = (half + c, half + 10.0 + c) if side > 0 else (-half - 10.0 - c, -half - c)
    stub = (0.5, half + c) if side > 0 else (-half - c, -0.5)
    return Part(
        name,
        (Prism(disk(x, AXLE_Z, p.axle_radius), "y", *stub), Prism(disk(x, AXLE_Z, p.wheel_radius), "y", *hub)),
        (0.12, 0.12, 0.12),
    )


def assembly(params: Params | None = None, name: str = "toy_car") -> Assembly:
    p = params or Params()
    if p.cabin_pegs not in CABIN_PEG_LAYOUTS or not 0 < p.wheelbase < p.length - 20.0:
        raise ValueError(f"toy_car: 1-3 cabin pegs, the wheelbase inside the chassis by 10 mm a side (got {p})")
    pegs = CABIN_PEG_LAYOUTS[p.cabin_pegs]
    half_len, half_w, axle_x = p.length / 2, p.width / 2, p.wheelbase / 2
    middle = rect(0, 0, p.length - 50.0, p.width)
    for x in pegs:
        middle = middle - bore(x, 0.0, p.peg_radius, p.clearance)
    chassis = [Prism(middle, "z", 10.0, 30.0)]
    for x0, x1, xa in ((-half_len, -half_len + 25.0, -axle_x), (half_len - 25.0, half_len, axle_x)):
        end = rect(0.5 * (x0 + x1), 20.0, x1 - x0, 20.0) - bore(xa, AXLE_Z, p.axle_radius, p.clearance)  # (x, z)
        chassis.append(Prism(end, "y", -half_w, half_w))
    cabin = [Prism(rect(-5.0, 0, 40, p.width - 4.0), "z", 30.0, 55.0)]
    cabin += [Prism(disk(x, 0.0, p.peg_radius), "z", 14.0, 30.0) for x in pegs]
    wheels = [
        _wheel(f"wheel_{end}_{side_name}", x, side, p)
        for end, x in (("rear", -axle_x), ("front", axle_x))
        for side_name, side in (("left", -1.0), ("right", 1.0))
    ]
    return Assembly(
        name=name,
        description="toy car: chassis, cabin on "
        + ("one peg" if len(pegs) == 1 else f"{'two' if len(pegs) == 2 else 'three'} pegs")
        + ", four wheels on stub axles pushed in from the sides",
        parts=(
            Part("chassis", tuple(chassis), (0.8, 0.2, 0.15)),
            Part("cabin", tuple(cabin), (0.9, 0.8, 0.3)),
            *wheels,
        ),
        joints=(
            Joint("cabin", tuple(range(1, 1 + len(pegs))), "chassis", "-z"),
            *(Joint(w.name, (0,), "chassis", "-y" if w.name.endswith("right") else "+y") for w in wheels),
        ),
    )
