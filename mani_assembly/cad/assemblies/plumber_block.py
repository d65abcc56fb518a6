"""Plumber's block (5 parts): a base with a half-bore, a shaft, a cap with the other half-bore and two bolts through
the cap flanges into the base (top-down). The shaft can drop in before the cap or slide in along x after it (a side
insertion): both orders are valid, the planner picks one.
"""

from __future__ import annotations

from mani_assembly.cad.assemblies._common import CLEARANCE_MM, Assembly, Joint, Part, Prism, bore, disk, rect

C = CLEARANCE_MM
AXIS_Z = 30.0
BOLT_Y = (-30.0, 30.0)


def _half(name: str, z0: float, z1: float, color: tuple[float, float, float]) -> Part:
    zc = 0.5 * (z0 + z1)
    core = rect(0.0, zc, 40.0, z1 - z0) - bore(0.0, AXIS_Z, 10.0)  # region in (y, z), extruded along x
    prisms = [Prism(core, "x", -20.0, 20.0)]
    for y in BOLT_Y:
        flange = rect(0.0, y, 40.0, 20.0) - bore(0.0, y, 4.0)  # region in (x, y)
        prisms.append(Prism(flange, "z", z0, z1))
    return Part(name, tuple(prisms), color)


def _bolt(name: str, y: float) -> Part:
    return Part(
        name,
        (Prism(disk(0.0, y, 4.0), "z", 6.0, 45.0), Prism(disk(0.0, y, 8.0), "z", 45.0, 52.0)),
        (0.6, 0.6, 0.65),
    )


def assembly() -> Assembly:
    return Assembly(
        name="plumber_block",
        description="plumber's block: base and cap around a shaft, two bolts through the flanges",
        parts=(
            _half("base", 0.0, AXIS_Z, (0.3, 0.4, 0.6)),
            Part("shaft", (Prism(disk(0.0, AXIS_Z, 10.0), "x", -50.0, 50.0),), (0.75, 0.75, 0.7)),
            _half("cap", AXIS_Z, 45.0, (0.35, 0.55, 0.75)),
            _bolt("bolt_left", BOLT_Y[0]),
            _bolt("bolt_right", BOLT_Y[1]),
        ),
        joints=(
            Joint("bolt_left", (0,), "cap", "-z"),
            Joint("bolt_right", (0,), "cap", "-z"),
            Joint("bolt_left", (0,), "base", "-z"),
            Joint("bolt_right", (0,), "base", "-z"),
        ),
    )
