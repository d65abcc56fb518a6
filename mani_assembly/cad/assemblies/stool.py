"""Stool (5 parts): a seat, three legs pegged into it (top-down when the stool is upside down) and a stretcher bar
pushed sideways (+x) through two of the legs.

Order constraints: the stretcher needs both front legs in place, and pins them (they cannot leave before it goes).
The legs hang from the seat when the stool stands upright, so the planner must turn the assembly over.
"""

from __future__ import annotations

from mani_assembly.cad.assemblies._common import CLEARANCE_MM, Assembly, Joint, Part, Prism, bore, disk, rect

C = CLEARANCE_MM
LEGS = {"leg_front_left": (-40.0, -20.0), "leg_front_right": (40.0, -20.0), "leg_back": (0.0, 35.0)}
STRETCHER_Z = 40.0


def _leg(name: str, x: float, y: float) -> Part:
    prisms = [
        Prism(disk(x, y, 10.0), "z", 0.0, STRETCHER_Z - 10.0),
        Prism(disk(x, y, 10.0), "z", STRETCHER_Z + 10.0, 100.0),
        Prism(disk(x, y, 6.0), "z", 100.0, 115.0),  # peg into the seat
    ]
    if y < 0:  # a front leg: a square joint block with a cross hole along x (region in y-z)
        section = rect(y, STRETCHER_Z, 20.0, 20.0) - bore(y, STRETCHER_Z, 4.0)
        prisms.insert(1, Prism(section, "x", x - 10.0, x + 10.0))
    else:
        prisms.insert(1, Prism(disk(x, y, 10.0), "z", STRETCHER_Z - 10.0, STRETCHER_Z + 10.0))
    return Part(name, tuple(prisms), (0.8, 0.6, 0.35))


def assembly() -> Assembly:
    seat = disk(0, 0, 62.0)
    for x, y in LEGS.values():
        seat = seat - bore(x, y, 6.0)
    stretcher = Part(
        "stretcher",
        (Prism(disk(-20.0, STRETCHER_Z, 4.0), "x", -92.0, 55.0),),  # region in (y, z)
        (0.7, 0.25, 0.2),
    )
    return Assembly(
        name="stool",
        description="three-legged stool: seat, three pegged legs, a stretcher through the two front legs",
        parts=(
            Part("seat", (Prism(seat, "z", 100.0, 115.0),), (0.45, 0.3, 0.2)),
            *(_leg(name, x, y) for name, (x, y) in LEGS.items()),
            stretcher,
        ),
        joints=(
            *(Joint(name, (3,), "seat", "+z") for name in LEGS),
            Joint("stretcher", (0,), "leg_front_left", "-x"),
            Joint("stretcher", (0,), "leg_front_right", "+x"),
        ),
    )
