"""Gamepad (6 parts): a bottom shell with four differently shaped pegs (round, square, hexagon, cross) on standoffs,
two buttons standing on it, a top shell that goes down over the four pegs and both button stems at once, and two
thumbsticks dropped into the top shell.

Order constraints: the buttons before the top shell (their flanges sit under it), the sticks after it.
"""

from __future__ import annotations

from mani_assembly.cad.assemblies._common import (
    Assembly,
    Joint,
    Part,
    Prism,
    bore,
    clearance_hole,
    cross_shape,
    disk,
    ngon,
    rect,
)

PEGS = {
    "round": lambda x, y: disk(x, y, 4.0),
    "square": lambda x, y: rect(x, y, 8.0, 8.0),
    "hexagon": lambda x, y: ngon(x, y, 5.0, 6),
    "cross": lambda x, y: cross_shape(x, y, 10.0, 4.0),
}
PEG_XY = {"round": (-50.0, -20.0), "square": (50.0, -20.0), "hexagon": (-50.0, 20.0), "cross": (50.0, 20.0)}
BUTTONS = {"button_a": (25.0, 5.0), "button_b": (35.0, -8.0)}
STICKS = {"stick_left": (-25.0, 0.0), "stick_right": (10.0, 15.0)}
Z_PLATE, Z_STAND, Z_TOP = 8.0, 14.0, 24.0


def assembly() -> Assembly:
    bottom = [Prism(rect(0, 0, 120, 60), "z", 0.0, Z_PLATE)]
    bottom += [Prism(rect(*PEG_XY[k], 14.0, 14.0), "z", Z_PLATE, Z_STAND) for k in PEGS]
    bottom += [Prism(PEGS[k](*PEG_XY[k]), "z", Z_STAND, Z_TOP) for k in PEGS]
    top = rect(0, 0, 120, 60)
    for k in PEGS:
        top = top - clearance_hole(PEGS[k](*PEG_XY[k]))
    for x, y in BUTTONS.values():
        top = top - bore(x, y, 4.0)
    for x, y in STICKS.values():
        top = top - bore(x, y, 3.0)
    buttons = [
        Part(name, (Prism(disk(x, y, 7.0), "z", Z_PLATE, 11.0), Prism(disk(x, y, 4.0), "z", 11.0, 28.0)), color)
        for (name, (x, y)), color in zip(BUTTONS.items(), [(0.8, 0.2, 0.2), (0.2, 0.7, 0.3)], strict=True)
    ]
    sticks = [
        Part(
            name,
            (Prism(disk(x, y, 3.0), "z", Z_STAND + 2.0, Z_TOP), Prism(disk(x, y, 9.0), "z", Z_TOP, 36.0)),
            (0.15, 0.15, 0.15),
        )
        for name, (x, y) in STICKS.items()
    ]
    return Assembly(
        name="gamepad",
        description="gamepad: bottom shell with 4 shaped pegs, 2 buttons, top shell over all pegs at once, 2 sticks",
        parts=(
            Part("bottom_shell", tuple(bottom), (0.3, 0.3, 0.35)),
            *buttons,
            Part("top_shell", (Prism(top, "z", Z_STAND, Z_TOP),), (0.55, 0.55, 0.6)),
            *sticks,
        ),
        joints=(
            *(Joint("bottom_shell", (5 + i,), "top_shell", "+z") for i in range(4)),
            *(Joint(name, (1,), "top_shell", "+z") for name in BUTTONS),
            *(Joint(name, (0,), "top_shell", "-z") for name in STICKS),
        ),
    )
