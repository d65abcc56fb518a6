"""The script of a whole-assembly rollout: a plan's segments compiled into the operations ``Assembly-v1`` runs.

A plan (``tasks/<assembly>/plan.json``) lists joint-space segments per arm and says, for each, which part the arm
carries. What happens *between* segments is implied: when an arm's carried part changes, it must let go of the old
part and close on the new one. :func:`compile_script` makes those events explicit, so that the env only executes a
flat list of operations:

- ``move``: follow a segment's joint path (interpolated, joint position control); after a regrasp, once the inserting
  arm has let go, the holding arm moves back to its planned grasp joints (``rehold``);
- ``grasp``: close the fingers on a part, check that both fingers touch it, then hold it rigidly;
- ``release``: open the fingers and let go;
- ``insert``: the insertion, run by the user's controller through the insertion core (the plan's own ``insert``
  joint path is not followed: it is what a perfect grasp would need);
- ``retreat``: after the last release, the inserting arm backs its tool 5 cm away from the assembly.

Pure functions on the plan: nothing here touches the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mani_assembly.plans import Plan

OPEN_FINGER_M = 0.04  # each finger's opening when an arm lets go at the end (the Panda's full stroke)
ROLES = ("inserter", "holder")  # an operation's arm; the env's agent order: robot_uids[0] inserts, [1] holds
INSERTER, HOLDER = 0, 1
REHOLD = "rehold"
"""The move compiled after a regrasp, once the inserting arm has let go: the holding arm back at its planned grasp
joints (the regrasp approach's last waypoint), which takes the sub-assembly to its planned pose when the approach
was made where the part was (``Assembly-v1(regrasp_at_part=True)``), and is still otherwise."""


@dataclass(frozen=True)
class Operation:
    """One thing one arm does. ``step`` is the plan step it belongs to (-1: the holding arm's setup)."""

    kind: str  # move, grasp, release, insert, retreat
    arm: str  # inserter or holder
    step: int
    segment: str = ""  # the plan segment's kind, for a move
    q: np.ndarray | None = None  # (N, 7) joint waypoints, for a move
    part: str | None = None  # the part grasped, released, carried or inserted
    finger_opening_m: float = OPEN_FINGER_M  # each finger's opening while moving or after a release
    width_m: float = 0.0  # for a grasp: the planned distance between the contacts


def compile_script(plan: Plan) -> list[Operation]:
    """The plan's setup and steps as a flat list of operations (see the module docstring).

    Before each segment the segment's arm is made to carry what the segment says it carries (release, then grasp).
    Before the inserting arm acts in a step, the holding arm is made to hold the step's ``held`` part: that is where
    a regrasp (the holder's ``regrasp`` and ``approach`` segments, empty-handed) ends with the fingers closing.
    """
    carrying: dict[str, str | None] = {"inserter": None, "holder": None}
    script: list[Operation] = []

    def carry(arm: str, part: str | None, finger: float, step: int) -> None:
        if carrying[arm] == part:
            return
        if carrying[arm] is not None:
            script.append(Operation("release", arm, step, part=carrying[arm], finger_opening_m=finger))
        if part is not None:  # the width of the grasp this step plans (the first step's for the setup)
            planned = plan.steps[max(step, 0)]
            width = planned.width_moving_m if arm == "inserter" else planned.width_held_m
            script.append(Operation("grasp", arm, step, part=part, width_m=float(width)))
        carrying[arm] = part

    for seg in plan.setup:
        carry(seg.arm, seg.carrying, seg.finger_opening_m, -1)
        script.append(Operation("move", seg.arm, -1, seg.kind, seg.q, seg.carrying, seg.finger_opening_m))
    for step in plan.steps:
        regrasp = next((seg for seg in step.segments if seg.arm == "holder" and seg.kind == "approach"), None)
        for seg in step.segments:
            if seg.arm == "inserter":
                carry("holder", step.held, OPEN_FINGER_M, step.index)
            if seg.kind == "insert":
                script.append(Operation("insert", "inserter", step.index, "insert", seg.q, step.moving))
                continue
            carry(seg.arm, seg.carrying, seg.finger_opening_m, step.index)
            script.append(Operation("move", seg.arm, step.index, seg.kind, seg.q, seg.carrying, seg.finger_opening_m))
            if regrasp is not None and seg.arm == "inserter" and seg.kind == "release":
                script.append(Operation("move", "holder", step.index, REHOLD, regrasp.q[-1:], step.held))
    last = plan.steps[-1].index
    carry("inserter", None, OPEN_FINGER_M, last)
    script.append(Operation("retreat", "inserter", last))
    return script


def interpolate_joints(waypoints: np.ndarray, max_step: float, start: np.ndarray | None = None) -> np.ndarray:
    """Joint targets ``(K, n)`` along straight joint-space lines through ``waypoints`` (from ``start`` when given),
    no joint moving more than ``max_step`` (rad) between consecutive targets; the last target is the last waypoint."""
    return joint_targets(waypoints, max_step, start)[0]


def joint_targets(
    waypoints: np.ndarray, max_step: float, start: np.ndarray | None = None, corner_deg: float = 15.0
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`interpolate_joints`'s targets, and the indices of the targets that are *corners*: interior waypoints
    where the joint-space direction turns more than ``corner_deg``. A joint position controller lags its targets
    (about 0.12 rad at 1.5 rad/s in Assembly-v1), so an arm driven through a corner at speed cuts it: the beams' third
    pick, planned 10 mm from the holding arm, cut a corner into it (47 N). Stopping at each corner keeps the arm on
    the planned path."""
    points = np.asarray(waypoints, dtype=np.float64)
    if start is not None:
        points = np.concatenate([np.asarray(start, dtype=np.float64)[None], points])
    out, ends = [points[0]], []
    for a, b in zip(points[:-1], points[1:]):
        n = max(1, int(np.ceil(np.abs(b - a).max() / max_step)))
        out.extend(a + (b - a) * (k / n) for k in range(1, n + 1))
        ends.append(len(out) - 1)
    moves = [b - a for a, b in zip(points[:-1], points[1:])]
    corners = []
    for k in range(len(moves) - 1):  # the waypoint between moves k and k + 1
        u, v = moves[k], moves[k + 1]
        nu, nv = np.linalg.norm(u), np.linalg.norm(v)
        if nu > 1e-9 and nv > 1e-9 and np.dot(u, v) < np.cos(np.radians(corner_deg)) * nu * nv:
            corners.append(ends[k])
    offset = 1 if start is not None else 0  # the start itself is not a target
    return np.stack(out[offset:]), np.array(corners, dtype=np.int64) - offset


__all__ = [
    "HOLDER",
    "INSERTER",
    "OPEN_FINGER_M",
    "REHOLD",
    "ROLES",
    "Operation",
    "compile_script",
    "interpolate_joints",
    "joint_targets",
]
