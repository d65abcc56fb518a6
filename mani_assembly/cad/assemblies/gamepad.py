"""Gamepad (6 parts): a bottom shell with four differently shaped pegs (round, square, hexagon, cross) on standoffs,
two buttons whose flanges go down into a collar on it, a top shell that goes down over the four pegs and both button
stems at once, and two thumbsticks dropped into the top shell.

Order constraints: the buttons before the top shell (their flanges sit under it), the sticks after it.

The collar (:data:`COLLAR_WALL_MM` thick, as high as the flanges) is what locates the buttons: a button that only
rested on the plate was a placement, not an insertion, and stood wherever the error left it (1.6-1.8 mm off under
the 4 mm / 4 deg error, leaving the top shell's bores no room to go over its stem). The stem's bore in the top shell
takes two clearances, the collar's and the shell's pegs', as both locate the parts it joins.

:class:`Params` gives the family: the shape of the peg in each corner (round, square, hexagon or cross; two to four
corners), one or two buttons and sticks, the shell's size and the clearance. The defaults are the shipped assembly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from manifold3d import CrossSection

from mani_assembly.cad.assemblies._common import (
    CLEARANCE_MM,
    Assembly,
    Joint,
    Part,
    Prism,
    bore,
    clearance_hole,
    cross_shape,
    disk,
    draw_clearance,
    draw_mm,
    ngon,
    rect,
)

PEGS = {
    "round": lambda x, y: disk(x, y, 4.0),
    "square": lambda x, y: rect(x, y, 8.0, 8.0),
    "hexagon": lambda x, y: ngon(x, y, 5.0, 6),
    "cross": lambda x, y: cross_shape(x, y, 10.0, 4.0),
}
PEG_CORNERS = ((-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0))
"""The corners the pegs sit in, in the order of ``Params.pegs``, each 10 mm in from the shell's ends and sides."""
BUTTONS = {"button_a": (24.0, 7.0), "button_b": (35.0, -8.0)}
"""Where the buttons stand (mm): 18.6 mm apart, so that the collar's wall between the two flanges (3.6 mm) keeps a
bevelled opening (the ``paper`` preset's lead-in) for each."""
STICKS = {"stick_left": (-25.0, 0.0), "stick_right": (10.0, 15.0)}
Z_PLATE, Z_STAND, Z_TOP = 8.0, 14.0, 24.0
FLANGE_RADIUS_MM, Z_FLANGE = 7.0, 11.0
COLLAR_WALL_MM, SEAT_MM = 2.0, 1.0
"""The collar's wall round each flange, and the flange's lowest mm (it rests on the plate, so it is not part of the
joint's section, which must keep the clearance all round) (mm)."""
BUTTON_COLORS = {"button_a": (0.8, 0.2, 0.2), "button_b": (0.2, 0.7, 0.3)}


@dataclass(frozen=True)
class Params:
    """The gamepad's dimensions (mm) and choices."""

    pegs: tuple[str, ...] = ("round", "square", "hexagon", "cross")
    buttons: int = 2
    sticks: int = 2
    length: float = 120.0
    width: float = 60.0
    clearance: float = CLEARANCE_MM

    @classmethod
    def sample(cls, rng: np.random.Generator) -> Params:
        """Four pegs, each corner's shape drawn from the four (repeats allowed). Of the first build's variants, every
        one with four pegs and a shell of at most 125 x 61.5 mm planned, and six of the seven with two or three pegs
        or a longer shell did not (the holding arm's grasps on the bottom shell)."""
        return cls(
            pegs=tuple(str(k) for k in rng.choice(list(PEGS), size=len(PEG_CORNERS))),
            buttons=int(rng.integers(1, 3)),
            sticks=int(rng.integers(1, 3)),
            length=draw_mm(rng, 120.0, 126.0),  # shorter puts button_b on a standoff
            width=draw_mm(rng, 56.0, 62.0),
            clearance=draw_clearance(rng),
        )


def _peg_xy(corner: int, p: Params) -> tuple[float, float]:
    sx, sy = PEG_CORNERS[corner]
    return sx * (p.length / 2 - 10.0), sy * (p.width / 2 - 10.0)


def _collar(buttons: dict[str, tuple[float, float]], clearance: float) -> CrossSection:
    """The collar round the buttons' flanges (one region: the buttons stand closer than two collars' width)."""
    outer = FLANGE_RADIUS_MM + clearance + COLLAR_WALL_MM
    region = None
    for x, y in buttons.values():
        region = disk(x, y, outer) if region is None else region + disk(x, y, outer)
    for x, y in buttons.values():
        region = region - bore(x, y, FLANGE_RADIUS_MM, clearance)
    return region


def assembly(params: Params | None = None, name: str = "gamepad") -> Assembly:
    p = params or Params()
    if not 1 <= p.buttons <= 2 or not 1 <= p.sticks <= 2 or not set(p.pegs) <= set(PEGS) or len(p.pegs) < 2:
        raise ValueError(
            f"gamepad: 2-4 pegs, each one of {list(PEGS)} (corners in order), 1-2 buttons and 1-2 sticks (got {p})"
        )
    pegs = [(shape, _peg_xy(corner, p)) for corner, shape in enumerate(p.pegs)]
    buttons = dict(list(BUTTONS.items())[: p.buttons])
    sticks = dict(list(STICKS.items())[: p.sticks])
    bottom = [Prism(rect(0, 0, p.length, p.width), "z", 0.0, Z_PLATE)]
    bottom += [Prism(rect(*xy, 14.0, 14.0), "z", Z_PLATE, Z_STAND) for _, xy in pegs]
    bottom += [Prism(PEGS[shape](*xy), "z", Z_STAND, Z_TOP) for shape, xy in pegs]
    bottom += [Prism(_collar(buttons, p.clearance), "z", Z_PLATE, Z_FLANGE)]
    top = rect(0, 0, p.length, p.width)
    for shape, xy in pegs:
        top = top - clearance_hole(PEGS[shape](*xy), p.clearance)
    for x, y in buttons.values():
        top = top - bore(x, y, 4.0, 2 * p.clearance)
    for x, y in sticks.values():
        top = top - bore(x, y, 3.0, p.clearance)
    button_parts = [
        Part(
            name,
            (
                Prism(disk(x, y, FLANGE_RADIUS_MM), "z", Z_PLATE, Z_FLANGE),
                Prism(disk(x, y, 4.0), "z", Z_FLANGE, 28.0),
                # the flange above its seat: the joint's section, clear of the plate it rests on
                Prism(disk(x, y, FLANGE_RADIUS_MM), "z", Z_PLATE + SEAT_MM, Z_FLANGE),
            ),
            color,
        )
        for name, (x, y) in buttons.items()
        for color in (BUTTON_COLORS[name],)
    ]
    stick_parts = [
        Part(
            name,
            (Prism(disk(x, y, 3.0), "z", Z_STAND + 2.0, Z_TOP), Prism(disk(x, y, 9.0), "z", Z_TOP, 36.0)),
            (0.15, 0.15, 0.15),
        )
        for name, (x, y) in sticks.items()
    ]
    n = len(pegs)
    return Assembly(
        name=name,
        description=f"gamepad: bottom shell with {n} shaped pegs, {p.buttons} buttons in a collar, top shell over all "
        f"pegs at once, {p.sticks} sticks",
        parts=(
            Part("bottom_shell", tuple(bottom), (0.3, 0.3, 0.35)),
            *button_parts,
            Part("top_shell", (Prism(top, "z", Z_STAND, Z_TOP),), (0.55, 0.55, 0.6)),
            *stick_parts,
        ),
        joints=(
            *(Joint("bottom_shell", (1 + n + i,), "top_shell", "+z") for i in range(n)),
            *(Joint(name, (2,), "bottom_shell", "-z") for name in buttons),
            *(Joint(name, (1,), "top_shell", "+z") for name in buttons),
            *(Joint(name, (0,), "top_shell", "-z") for name in sticks),
        ),
    )
