"""Beam structure (5 parts): a base beam, two posts (top-down), a top beam over both posts at once (top-down) and a
locking pin pushed sideways (+y) through the left post's top peg, which keeps the top beam from lifting off.

Order constraints the planner must find: posts before the top beam, the top beam before the pin.
"""

from __future__ import annotations

from mani_assembly.cad.assemblies._common import CLEARANCE_MM, Assembly, Joint, Part, Prism, bore, disk, rect

C = CLEARANCE_MM
POST_X = (-50.0, 50.0)
PEG = 20.0  # square peg side
PIN_Z = 137.5


def _beam(name: str, z0: float, z1: float, color: tuple[float, float, float]) -> Part:
    region = rect(0, 0, 140, 30)
    for x in POST_X:
        region = region - rect(x, 0, PEG + 2 * C, PEG + 2 * C)
    return Part(name, (Prism(region, "z", z0, z1),), color)


def _post(name: str, x: float, pinned: bool) -> Part:
    prisms = [
        Prism(rect(x, 0, PEG, PEG), "z", 0.0, 20.0),  # into the base beam
        Prism(rect(x, 0, 30, 30), "z", 20.0, 100.0),  # body
        Prism(rect(x, 0, PEG, PEG), "z", 100.0, 130.0),  # into the top beam
    ]
    if pinned:  # the peg goes on above the top beam, with a cross hole for the pin (region in x-z)
        prisms.append(Prism(rect(x, 137.5, PEG, 15.0) - bore(x, PIN_Z, 4.0), "y", -PEG / 2, PEG / 2))
    return Part(name, tuple(prisms), (0.85, 0.65, 0.35))


def assembly() -> Assembly:
    pin = Part(
        "pin",
        (
            Prism(disk(POST_X[0], PIN_Z, 4.0), "y", -20.0, 16.0),  # shaft, through the peg
            Prism(disk(POST_X[0], PIN_Z, 8.0), "y", -32.0, -20.0),  # head, where it is held
        ),
        (0.8, 0.2, 0.2),
    )
    return Assembly(
        name="beams",
        description="beam structure: base beam, two posts, top beam on both posts at once, side locking pin",
        parts=(
            _beam("base_beam", 0.0, 20.0, (0.35, 0.45, 0.7)),
            _post("post_left", POST_X[0], pinned=True),
            _post("post_right", POST_X[1], pinned=False),
            _beam("top_beam", 100.0, 130.0, (0.35, 0.6, 0.45)),
            pin,
        ),
        joints=(
            Joint("post_left", (0,), "base_beam", "-z"),
            Joint("post_right", (0,), "base_beam", "-z"),
            Joint("post_left", (2,), "top_beam", "+z"),
            Joint("post_right", (2,), "top_beam", "+z"),
            Joint("pin", (0,), "post_left", "+y"),
        ),
    )
