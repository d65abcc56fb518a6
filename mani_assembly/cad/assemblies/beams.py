"""Beam structure (5 parts): a base beam, two posts (top-down), a top beam over both posts at once (top-down) and a
locking pin pushed sideways (+y) through the left post's top peg, which keeps the top beam from lifting off.

Order constraints the planner must find: posts before the top beam, the top beam before the pin.

:class:`Params` gives the family: 2 or 3 posts, their spacing, the peg, the height, the beam section, which post is
pinned and from which side the pin goes in, and the clearance. The defaults are the shipped assembly.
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


@dataclass(frozen=True)
class Params:
    """The beam structure's dimensions (mm) and choices."""

    posts: int = 2
    spacing: float = 50.0  # post centre to the middle
    peg: float = 20.0  # square peg side
    height: float = 100.0  # top of the post bodies (the top beam's underside)
    width: float = 30.0  # beam width and post body side
    pin_radius: float = 4.0
    pinned_post: str = "left"
    pin_from: str = "-y"  # the side the pin starts on; it goes in towards the other
    clearance: float = CLEARANCE_MM

    @classmethod
    def sample(cls, rng: np.random.Generator) -> Params:
        posts = int(rng.integers(2, 4))
        peg = draw_mm(rng, 16.0, 22.0)
        return cls(
            posts=posts,
            spacing=draw_mm(rng, 45.0 if posts == 3 else 40.0, 58.0),
            peg=peg,
            height=draw_mm(rng, 85.0, 110.0),
            width=draw_mm(rng, peg + 9.0, 34.0),
            pin_radius=draw_mm(rng, 3.0, 4.5),
            pinned_post=str(rng.choice(["left", "right"])),
            pin_from=str(rng.choice(["-y", "+y"])),
            clearance=draw_clearance(rng),
        )


def _post_positions(p: Params) -> dict[str, float]:
    if p.posts == 2:
        return {"post_left": -p.spacing, "post_right": p.spacing}
    if p.posts == 3:
        return {"post_left": -p.spacing, "post_middle": 0.0, "post_right": p.spacing}
    raise ValueError(f"beams: {p.posts} posts; the family has 2 or 3")


def _beam(name: str, z0: float, z1: float, p: Params, color: tuple[float, float, float]) -> Part:
    region = rect(0, 0, 2 * p.spacing + 40.0, p.width)
    for x in _post_positions(p).values():
        region = region - rect(x, 0, p.peg + 2 * p.clearance, p.peg + 2 * p.clearance)
    return Part(name, (Prism(region, "z", z0, z1),), color)


def _post(name: str, x: float, pinned: bool, p: Params) -> Part:
    h = p.height
    prisms = [
        Prism(rect(x, 0, p.peg, p.peg), "z", 0.0, 20.0),  # into the base beam
        Prism(rect(x, 0, p.width, p.width), "z", 20.0, h),  # body
        Prism(rect(x, 0, p.peg, p.peg), "z", h, h + 30.0),  # into the top beam
    ]
    if pinned:  # the peg goes on above the top beam, with a cross hole for the pin (region in x-z)
        section = rect(x, h + 37.5, p.peg, 15.0) - bore(x, h + 37.5, p.pin_radius, p.clearance)
        prisms.append(Prism(section, "y", -p.peg / 2, p.peg / 2))
    return Part(name, tuple(prisms), (0.85, 0.65, 0.35))


def _pin(x: float, p: Params) -> Part:
    z, half = p.height + 37.5, p.peg / 2
    shaft, head = ((-half - 10.0, half + 6.0), (-half - 22.0, -half - 10.0))
    if p.pin_from == "+y":
        shaft, head = (-shaft[1], -shaft[0]), (-head[1], -head[0])
    return Part(
        "pin",
        (
            Prism(disk(x, z, p.pin_radius), "y", *shaft),  # shaft, through the peg
            Prism(disk(x, z, 2.0 * p.pin_radius), "y", *head),  # head, where it is held
        ),
        (0.8, 0.2, 0.2),
    )


def assembly(params: Params | None = None, name: str = "beams") -> Assembly:
    p = params or Params()
    if p.pinned_post not in ("left", "right") or p.pin_from not in ("-y", "+y"):
        raise ValueError(f"beams: pinned_post is left or right, pin_from -y or +y (got {p})")
    posts = _post_positions(p)
    pinned = f"post_{p.pinned_post}"
    return Assembly(
        name=name,
        description=f"beam structure: base beam, {COUNT_WORDS[p.posts]} posts, top beam on "
        f"{'both' if p.posts == 2 else 'all'} posts at once, side locking pin",
        parts=(
            _beam("base_beam", 0.0, 20.0, p, (0.35, 0.45, 0.7)),
            *(_post(post, x, post == pinned, p) for post, x in posts.items()),
            _beam("top_beam", p.height, p.height + 30.0, p, (0.35, 0.6, 0.45)),
            _pin(posts[pinned], p),
        ),
        joints=(
            *(Joint(post, (0,), "base_beam", "-z") for post in posts),
            *(Joint(post, (2,), "top_beam", "+z") for post in posts),
            Joint("pin", (0,), pinned, "+y" if p.pin_from == "-y" else "-y"),
        ),
    )
