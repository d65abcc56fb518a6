"""Drone (9 parts): a cross-shaped hub with four square sockets, four cantilevered arms pushed sideways into the
sockets (held only by 20 mm of socket), and four propellers dropped top-down onto the pins at the arm tips.

Order constraints: each arm before its propeller; a propeller pins its arm (the arm cannot leave while it is on).
"""

from __future__ import annotations

from mani_assembly.cad.assemblies._common import (
    CLEARANCE_MM,
    Assembly,
    Joint,
    Part,
    Prism,
    bore,
    clearance_hole,
    disk,
    rect,
)

ARM = 12.0  # square section of an arm
Z_AXIS = 15.0
TIP = 102.0  # distance of the propeller pin from the hub centre
ARM_END = 112.0
DIRECTIONS = {"east": (1, 0), "north": (0, 1), "west": (-1, 0), "south": (0, -1)}


def _socket(dx: int, dy: int) -> Prism:
    wall = rect(0.0, Z_AXIS, 20.0, 30.0) - clearance_hole(rect(0.0, Z_AXIS, ARM, ARM))
    if dx:
        lo, hi = (10.0, 30.0) if dx > 0 else (-30.0, -10.0)
        return Prism(wall, "x", lo, hi)  # region in (y, z)
    lo, hi = (10.0, 30.0) if dy > 0 else (-30.0, -10.0)
    return Prism(wall, "y", lo, hi)  # region in (x, z)


def _arm(name: str, dx: int, dy: int) -> Part:
    axis = "x" if dx else "y"
    sign = dx or dy
    # the section inside the socket is its own prism so the joint check can name it
    inner = (10.0 + CLEARANCE_MM, 30.0) if sign > 0 else (-30.0, -10.0 - CLEARANCE_MM)
    outer = (30.0, ARM_END) if sign > 0 else (-ARM_END, -30.0)
    pin_xy = (dx * TIP, dy * TIP)
    return Part(
        name,
        (
            Prism(rect(0.0, Z_AXIS, ARM, ARM), axis, *inner),
            Prism(rect(0.0, Z_AXIS, ARM, ARM), axis, *outer),
            Prism(disk(*pin_xy, 3.0), "z", Z_AXIS + ARM / 2, Z_AXIS + ARM / 2 + 12.0),
        ),
        (0.25, 0.25, 0.3),
    )


def _propeller(name: str, dx: int, dy: int) -> Part:
    x, y = dx * TIP, dy * TIP
    z0 = Z_AXIS + ARM / 2
    blade = rect(0.0, 0.0, 70.0, 8.0).rotate(45.0).translate([x, y])
    return Part(
        name,
        (
            Prism(disk(x, y, 7.0) - bore(x, y, 3.0), "z", z0, z0 + 7.0),
            Prism((blade + disk(x, y, 7.0)) - bore(x, y, 3.0), "z", z0 + 7.0, z0 + 12.0),
        ),
        (0.85, 0.5, 0.15),
    )


def _towards_hub(dx: int, dy: int) -> str:
    """How an arm on side ``(dx, dy)`` goes into its socket: towards the hub."""
    return ("-" if dx + dy > 0 else "+") + ("x" if dx else "y")


def assembly() -> Assembly:
    hub = [Prism(rect(0, 0, 20, 20), "z", 0.0, 30.0), *(_socket(dx, dy) for dx, dy in DIRECTIONS.values())]
    arms = [_arm(f"arm_{k}", dx, dy) for k, (dx, dy) in DIRECTIONS.items()]
    props = [_propeller(f"prop_{k}", dx, dy) for k, (dx, dy) in DIRECTIONS.items()]
    return Assembly(
        name="drone",
        description="drone: hub with four sockets, four cantilevered arms inserted sideways, four propellers on top",
        parts=(Part("hub", tuple(hub), (0.2, 0.35, 0.6)), *arms, *props),
        joints=(
            *(Joint(f"arm_{k}", (0,), "hub", _towards_hub(dx, dy)) for k, (dx, dy) in DIRECTIONS.items()),
            *(Joint(a.name, (2,), p.name, "+z") for a, p in zip(arms, props, strict=True)),
        ),
    )
