"""Toy car (6 parts): a chassis, a cabin pegged on top (top-down, two pegs) and four wheels whose stub axles go
sideways (+y / -y) into the chassis's axle bores.
"""

from __future__ import annotations

from mani_assembly.cad.assemblies._common import CLEARANCE_MM, Assembly, Joint, Part, Prism, bore, disk, rect

C = CLEARANCE_MM
AXLE_X = (-35.0, 35.0)
AXLE_Z = 18.0
CABIN_PEGS = (-15.0, 5.0)


def _wheel(name: str, x: float, side: float) -> Part:
    # region in (x, z), extruded along y; side = +1 (right, y > 0) or -1 (left)
    hub = (20.0 + C, 30.0 + C) if side > 0 else (-30.0 - C, -20.0 - C)
    stub = (0.5, 20.0 + C) if side > 0 else (-20.0 - C, -0.5)
    return Part(
        name,
        (Prism(disk(x, AXLE_Z, 4.0), "y", *stub), Prism(disk(x, AXLE_Z, 15.0), "y", *hub)),
        (0.12, 0.12, 0.12),
    )


def assembly() -> Assembly:
    middle = rect(0, 0, 50, 40)
    for x in CABIN_PEGS:
        middle = middle - bore(x, 0.0, 5.0)
    chassis = [Prism(middle, "z", 10.0, 30.0)]
    for x0, x1, xa in ((-50.0, -25.0, AXLE_X[0]), (25.0, 50.0, AXLE_X[1])):
        end = rect(0.5 * (x0 + x1), 20.0, x1 - x0, 20.0) - bore(xa, AXLE_Z, 4.0)  # region in (x, z)
        chassis.append(Prism(end, "y", -20.0, 20.0))
    cabin = [Prism(rect(-5.0, 0, 40, 36), "z", 30.0, 55.0)]
    cabin += [Prism(disk(x, 0.0, 5.0), "z", 14.0, 30.0) for x in CABIN_PEGS]
    wheels = [
        _wheel(f"wheel_{end}_{side_name}", x, side)
        for end, x in (("rear", AXLE_X[0]), ("front", AXLE_X[1]))
        for side_name, side in (("left", -1.0), ("right", 1.0))
    ]
    return Assembly(
        name="toy_car",
        description="toy car: chassis, cabin on two pegs, four wheels on stub axles pushed in from the sides",
        parts=(
            Part("chassis", tuple(chassis), (0.8, 0.2, 0.15)),
            Part("cabin", tuple(cabin), (0.9, 0.8, 0.3)),
            *wheels,
        ),
        joints=(
            Joint("cabin", (1, 2), "chassis", "-z"),
            *(Joint(w.name, (0,), "chassis", "-y" if w.name.endswith("right") else "+y") for w in wheels),
        ),
    )
