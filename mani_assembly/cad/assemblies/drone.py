"""Drone (9 parts): a cross-shaped hub with four square sockets, four cantilevered arms pushed sideways into the
sockets (held only by 20 mm of socket), and four propellers dropped top-down onto the pins at the arm tips.

Order constraints: each arm before its propeller; a propeller pins its arm (the arm cannot leave while it is on).

:class:`Params` gives the family: two to four arms (on which sides), the arm's section and reach, the propeller's
blades and the clearance. The defaults are the shipped assembly.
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
    clearance_hole,
    disk,
    draw_clearance,
    draw_mm,
    rect,
)

Z_AXIS = 15.0
DIRECTIONS = {"east": (1, 0), "north": (0, 1), "west": (-1, 0), "south": (0, -1)}


@dataclass(frozen=True)
class Params:
    """The drone's dimensions (mm) and choices."""

    arms: tuple[str, ...] = ("east", "north", "west", "south")
    arm: float = 12.0  # square section of an arm
    tip: float = 102.0  # distance of the propeller pin from the hub centre
    blade_length: float = 70.0
    blade_angle: float = 45.0  # degrees, about z
    clearance: float = CLEARANCE_MM

    @classmethod
    def sample(cls, rng: np.random.Generator) -> Params:
        count = int(rng.integers(2, 5))
        chosen = set(rng.choice(list(DIRECTIONS), size=count, replace=False).tolist())
        return cls(
            arms=tuple(k for k in DIRECTIONS if k in chosen),
            arm=draw_mm(rng, 10.0, 14.0),
            tip=draw_mm(rng, 85.0, 110.0),
            blade_length=draw_mm(rng, 55.0, 75.0),
            blade_angle=draw_mm(rng, 30.0, 60.0, 5.0),
            clearance=draw_clearance(rng),
        )


def _socket(dx: int, dy: int, p: Params) -> Prism:
    wall = rect(0.0, Z_AXIS, 20.0, 30.0) - clearance_hole(rect(0.0, Z_AXIS, p.arm, p.arm), p.clearance)
    if dx:
        lo, hi = (10.0, 30.0) if dx > 0 else (-30.0, -10.0)
        return Prism(wall, "x", lo, hi)  # region in (y, z)
    lo, hi = (10.0, 30.0) if dy > 0 else (-30.0, -10.0)
    return Prism(wall, "y", lo, hi)  # region in (x, z)


def _arm(name: str, dx: int, dy: int, p: Params) -> Part:
    axis = "x" if dx else "y"
    sign = dx or dy
    # the section inside the socket is its own prism so the joint check can name it
    inner = (10.0 + p.clearance, 30.0) if sign > 0 else (-30.0, -10.0 - p.clearance)
    end = p.tip + 10.0
    outer = (30.0, end) if sign > 0 else (-end, -30.0)
    pin_xy = (dx * p.tip, dy * p.tip)
    return Part(
        name,
        (
            Prism(rect(0.0, Z_AXIS, p.arm, p.arm), axis, *inner),
            Prism(rect(0.0, Z_AXIS, p.arm, p.arm), axis, *outer),
            Prism(disk(*pin_xy, 3.0), "z", Z_AXIS + p.arm / 2, Z_AXIS + p.arm / 2 + 12.0),
        ),
        (0.25, 0.25, 0.3),
    )


def _propeller(name: str, dx: int, dy: int, p: Params) -> Part:
    x, y = dx * p.tip, dy * p.tip
    z0 = Z_AXIS + p.arm / 2
    blade = rect(0.0, 0.0, p.blade_length, 8.0).rotate(p.blade_angle).translate([x, y])
    hole = bore(x, y, 3.0, p.clearance)
    return Part(
        name,
        (
            Prism(disk(x, y, 7.0) - hole, "z", z0, z0 + 7.0),
            Prism((blade + disk(x, y, 7.0)) - hole, "z", z0 + 7.0, z0 + 12.0),
        ),
        (0.85, 0.5, 0.15),
    )


def _towards_hub(dx: int, dy: int) -> str:
    """How an arm on side ``(dx, dy)`` goes into its socket: towards the hub."""
    return ("-" if dx + dy > 0 else "+") + ("x" if dx else "y")


def assembly(params: Params | None = None, name: str = "drone") -> Assembly:
    p = params or Params()
    if len(p.arms) < 2 or not set(p.arms) <= set(DIRECTIONS):
        raise ValueError(f"drone: two to four arms of {list(DIRECTIONS)} (got {p.arms})")
    sides = {k: DIRECTIONS[k] for k in DIRECTIONS if k in p.arms}
    hub = [Prism(rect(0, 0, 20, 20), "z", 0.0, 30.0), *(_socket(dx, dy, p) for dx, dy in sides.values())]
    arms = [_arm(f"arm_{k}", dx, dy, p) for k, (dx, dy) in sides.items()]
    props = [_propeller(f"prop_{k}", dx, dy, p) for k, (dx, dy) in sides.items()]
    count = {2: "two", 3: "three", 4: "four"}[len(sides)]
    return Assembly(
        name=name,
        description=f"drone: hub with {count} sockets, {count} cantilevered arms inserted sideways, {count} "
        "propellers on top",
        parts=(Part("hub", tuple(hub), (0.2, 0.35, 0.6)), *arms, *props),
        joints=(
            *(Joint(f"arm_{k}", (0,), "hub", _towards_hub(dx, dy)) for k, (dx, dy) in sides.items()),
            *(Joint(a.name, (2,), pr.name, "+z") for a, pr in zip(arms, props, strict=True)),
        ),
    )
