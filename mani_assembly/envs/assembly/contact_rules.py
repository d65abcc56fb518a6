"""Which contacts a plan expects while ``Assembly-v1``'s arms move between insertions, and which it does not.

A plan's transits (the ``move`` segments: to the pick, approach, lift, transfer, release, regrasp, and the final
retreat) were planned collision-free against the workcell. When one is not (a user's plan with a bad waypoint, a
fixture printed where the planner did not put it), the arm drives into something; position control then pushes
until the joint error settles, and a small final error hides the collision. So the env reads the contacts of the
last physics step every few control steps and ends the episode on the first contact the plan does not expect.

Expected, while moving:
- an arm's links against each other (the robot's own joints);
- an arm's hand (hand and finger links) against the part it carries (with the sub-assembly, when it carries that),
  the part it is about to grasp, and the part it last let go of;
- a part against its own fixture and the table while it rests in that fixture or is lifted out of it;
- parts of the sub-assembly against each other (the first part and every seated part);
- static bodies against static bodies.
Everything else is a collision: arm against arm, any non-hand link against anything outside its own arm, a hand
against another part, a carried part against another part, fixture, table or the ground, a part against another
part's fixture.

Pure functions on labelled bodies and per-pair forces: the env gives the labels (:class:`Body`) and the forces
(:func:`mani_assembly.sim.contacts.pair_forces`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

# A contact a plan does not expect counts above this force. The parts weigh 0.05-0.4 N; finger brushes and parts
# settling in their fixtures stay under 2 N at zero error (measured on the six shipped plans, docs/assembly.md);
# an arm driven into the other arm or into the held sub-assembly pushes with 100-270 N.
COLLISION_FORCE_N = 10.0
STATIC_KINDS = ("fixture", "table", "ground")


@dataclass(frozen=True)
class Body:
    """A simulated body, labelled for the contact rules: ``kind`` is ``arm``, ``part``, ``fixture`` (``name``: the
    part it holds), ``table``, ``ground`` or ``other``; an arm link has its ``arm`` index and whether it is ``hand``."""

    kind: str
    name: str
    arm: int = -1
    hand: bool = False

    def label(self, roles: tuple[str, ...] = ("inserter", "holder")) -> str:
        if self.kind == "arm":
            return f"{roles[self.arm]} {self.name}"
        return f"{self.kind} {self.name}" if self.kind in ("part", "fixture") else self.kind


@dataclass(frozen=True)
class PairContact:
    """The net force (N) between two bodies over the last physics step."""

    a: Body
    b: Body
    force_n: float


@dataclass(frozen=True)
class TransitState:
    """What may touch what right now: the sub-assembly's parts, the parts each arm's hand may touch, and the parts
    that may rest against their own fixture (and the table)."""

    assembled: frozenset[str]
    hand_parts: tuple[frozenset[str], ...]
    resting: frozenset[str]


def _expected_one_way(a: Body, b: Body, state: TransitState) -> bool:
    if a.kind == "arm":
        if b.kind == "arm":
            return a.arm == b.arm
        return a.hand and b.kind == "part" and b.name in state.hand_parts[a.arm]
    if a.kind == "part":
        if b.kind == "part":
            return a.name in state.assembled and b.name in state.assembled
        if b.kind == "fixture":
            return b.name == a.name and a.name in state.resting
        if b.kind == "table":
            return a.name in state.resting
    return False


def is_expected(contact: PairContact, state: TransitState) -> bool:
    """Whether the plan expects ``contact`` in a transit (the rules in the module docstring)."""
    a, b = contact.a, contact.b
    if a.kind in STATIC_KINDS and b.kind in STATIC_KINDS:
        return True
    return _expected_one_way(a, b, state) or _expected_one_way(b, a, state)


def worst_unexpected(
    contacts: Iterable[PairContact], state: TransitState, min_force_n: float = COLLISION_FORCE_N
) -> PairContact | None:
    """The strongest contact the plan does not expect, if its force exceeds ``min_force_n``; else None."""
    worst = None
    for contact in contacts:
        if contact.force_n > min_force_n and not is_expected(contact, state):
            if worst is None or contact.force_n > worst.force_n:
                worst = contact
    return worst
