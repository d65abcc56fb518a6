"""The transit watch of ``Assembly-v1``: the contacts of the plan's moves read from PhysX, judged by the rules of
:mod:`~mani_assembly.envs.assembly.contact_rules`, and the parts waiting in their fixtures checked for knocks.

A contact the plan does not expect above ``COLLISION_FORCE_N`` fails the episode with ``collision_in_transit``,
naming both bodies and the force (``transit_contacts="fail"``), or is recorded once per step, segment and pair with
its peak force (``"record"``). A waiting part knocked more than ``DISTURBED_M`` or ``DISTURBED_DEG`` out of its
fixture fails it with ``part_dropped``.
"""

from __future__ import annotations

import numpy as np
from mani_skill.envs.sapien_env import BaseEnv

from mani_assembly.envs.assembly.contact_rules import (
    COLLISION_FORCE_N,
    Body,
    PairContact,
    TransitState,
    is_expected,
    worst_unexpected,
)
from mani_assembly.envs.assembly.script import ROLES, Operation
from mani_assembly.sim.config import SIM_FREQ
from mani_assembly.sim.contacts import pair_forces

DISTURBED_M = 0.005  # a part waiting in its fixture that moved this far was knocked out of it
DISTURBED_DEG = 5.0  # or turned this far
OTHER_BODY = Body("other", "")


def label_bodies(ground, table, fixtures: dict, parts: dict, arms: list) -> dict:
    """Every PhysX entity a transit's contacts may name, labelled for the contact rules: the ground, the table, the
    fixtures and parts (by part name), and each arm's links (hand or not)."""
    bodies = {ground._objs[0]: Body("ground", "ground"), table._objs[0]: Body("table", "table")}
    for name, actor in fixtures.items():
        bodies[actor._objs[0]] = Body("fixture", name)
    for name, actor in parts.items():
        bodies[actor._objs[0]] = Body("part", name)
    for i, arm in enumerate(arms):
        for link in arm.robot.get_links():
            hand = "finger" in link.name or "hand" in link.name
            bodies[link._objs[0].entity] = Body("arm", link.name, arm=i, hand=hand)
    return bodies


def grasped_by(script: list[Operation], op_index: int) -> set[str]:
    """The parts the script has grasped by operation ``op_index`` (held, welded or inserted parts are not waiting in
    their fixtures)."""
    return {op.part for op in script[: op_index + 1] if op.kind == "grasp"}


def transit_state(env: BaseEnv, op: Operation) -> TransitState:
    """What the plan lets touch what during the move ``op``: the sub-assembly; per arm, the part it carries, the
    part it is about to grasp and the part it last let go of (with the sub-assembly when one of them is in it); the
    parts resting in their fixtures (a lifted part until its lift ends)."""
    script, index = env.script, env.op_index
    assembled = frozenset({env.plan.first_part, *env.welds})
    hand_parts = []
    for arm, role in enumerate(ROLES):
        parts = {env.carried[arm]}
        later = (o for o in script[index + 1 :] if o.arm == role and o.kind == "grasp")
        parts.add(next((o.part for o in later), None))  # the part it is about to grasp
        for o in reversed(script[: index + 1]):  # the part it last let go of
            if o.arm == role and o.kind in ("grasp", "release"):
                parts.add(o.part if o.kind == "release" else None)
                break
        parts.discard(None)
        hand_parts.append(frozenset(parts | assembled if parts & assembled else parts))
    resting = set(env.parts) - grasped_by(script, index)
    if op.segment == "lift" and env.carried[ROLES.index(op.arm)] is not None:
        resting.add(env.carried[ROLES.index(op.arm)])
    return TransitState(assembled, tuple(hand_parts), frozenset(resting))


class TransitWatch:
    """One episode's transit checks: ``check(op)`` every few control steps of a move, ``check_waiting_parts()`` at
    the end of each; ``collisions`` lists what ``"record"`` recorded (step, segment, the two bodies, peak N)."""

    def __init__(self, env: BaseEnv, bodies: dict, mode: str):
        self.env, self.bodies, self.mode = env, bodies, mode
        self.collisions: list[dict] = []
        self._cache: tuple = (-1, None, {})  # (op index, TransitState, pair verdicts) of the last check

    def check(self, op: Operation) -> None:
        """The strongest contact of the last physics step the plan does not expect, above ``COLLISION_FORCE_N``,
        fails the episode or is recorded; then a waiting part knocked in its fixture fails it."""
        env = self.env
        if self._cache[0] != env.op_index:  # what may touch what changes only between operations
            self._cache = (env.op_index, transit_state(env, op), {})
        _, state, verdicts = self._cache
        bodies = self.bodies

        def unexpected(a, b) -> bool:  # per pair of entities, once per operation
            if (a, b) not in verdicts:
                contact = PairContact(bodies.get(a, OTHER_BODY), bodies.get(b, OTHER_BODY), 0.0)
                verdicts[(a, b)] = not is_expected(contact, state)
            return verdicts[(a, b)]

        contacts = [
            PairContact(bodies.get(a, OTHER_BODY), bodies.get(b, OTHER_BODY), force)
            for a, b, force in pair_forces(env.scene, 1.0 / SIM_FREQ, keep=unexpected)
        ]
        worst = worst_unexpected(contacts, state, COLLISION_FORCE_N)
        if worst is not None:
            names, segment = [worst.a.label(ROLES), worst.b.label(ROLES)], f"{op.arm} {op.segment or op.kind}"
            if self.mode == "fail":
                return env.fail(
                    "collision_in_transit",
                    f"{segment}: {names[0]} against {names[1]}, {worst.force_n:.0f} N (a contact the plan does not "
                    f"expect; the limit is {COLLISION_FORCE_N:.0f} N)",
                )
            self._record(env.current_step, segment, names, round(worst.force_n, 1))
        self.check_waiting_parts()

    def _record(self, step: int, segment: str, names: list[str], force_n: float) -> None:
        seen = next(
            (c for c in self.collisions if (c["step"], c["segment"], c["bodies"]) == (step, segment, names)), None
        )
        if seen is None:
            self.collisions.append({"step": step, "segment": segment, "bodies": names, "force_n": force_n})
        else:
            seen["force_n"] = max(seen["force_n"], force_n)

    def check_waiting_parts(self) -> None:
        """Fail with ``part_dropped`` when a part not yet grasped moved or turned in its fixture (read from the
        PhysX body's pose: this runs every other transit step)."""
        env = self.env
        grasped = grasped_by(env.script, env.op_index)
        for name in env.parts:
            if name in grasped:
                continue
            now = env.parts[name]._objs[0].get_pose()
            rest_p, rest_q = env.rest_pq[name]
            moved = float(np.linalg.norm(now.p - rest_p))
            turned = float(np.degrees(2 * np.arccos(min(1.0, abs(float(np.dot(now.q, rest_q)))))))
            if moved > DISTURBED_M or turned > DISTURBED_DEG:
                return env.fail(
                    "part_dropped", f"{name} moved {moved * 1e3:.1f} mm and turned {turned:.1f} deg in its fixture"
                )


__all__ = ["TransitWatch", "label_bodies", "transit_state"]
