"""The plan's arm motions: for one fixture layout, every segment the two arms move through, from the holding arm's
first pick to the last insertion (:func:`plan_motions`), and the check that every pick can be reached before any of
them is planned (:func:`check_descents`).

A segment is straight or found by RRT-connect: straight Cartesian lines (IK every :data:`CART_STEP_M`) for the
descents onto a grasp, the lifts, the retreats and the approaches, RRT-connect (:mod:`planners.motion`) from one to
the next. :class:`MotionPlanner` keeps the scene each is planned against: the table, the fixtures, the parts
assembled and the parts still in their fixtures, the other arm where it stands, and the part carried.
"""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from mani_assembly.geometry.collide import (
    hulls_body,
    pieces_body,
    translation,
)
from mani_assembly.plans import segment_entry
from mani_assembly.protocol import REGRASP_OPEN_M
from planners.fixtures import Fixture
from planners.motion import RESOLUTION, RRT_CHECKS, path_valid, required_clearance, rrt_connect, segment_valid
from planners.problem import AssemblyProblem, Step
from planners.robot import FINGER_MAX, PandaArm
from planners.state_check import StateCheck

PREGRASP_M = 0.08
RETREAT_M = 0.06
LIFT_EXTRA_M = 0.03
CART_STEP_M = 0.01
RRT_TRIES = 2
"""RRT-connect calls per motion before giving up (OMPL's RNG moves on between them)."""


class PlanningError(RuntimeError):
    """The assembly could not be planned; the message names the deepest node and the check that failed there."""


class MotionPlanner:
    """Environment bookkeeping for the RRT-connect motions between steps."""

    def __init__(self, problem: AssemblyProblem, fixtures: dict[str, Fixture], fixture_poses: dict[str, np.ndarray]):
        self.problem = problem
        self.fixture_bodies = {n: pieces_body(f.pieces).set_pose(fixture_poses[n]) for n, f in fixtures.items()}
        # part pose (CAD frame -> world) in its fixture
        self.pick_pose = {n: fixture_poses[n] @ f.part_in_fixture for n, f in fixtures.items()}
        self.waiting_bodies = {n: hulls_body(problem.hulls[n]).set_pose(self.pick_pose[n]) for n in fixtures}
        self.part_hulls = {n: hulls_body(problem.hulls[n]) for n in problem.names}  # CAD frame
        self.assembled_hulls = {n: hulls_body(problem.hulls[n], problem.T) for n in problem.names}  # as assembled
        self.rng = np.random.default_rng(0)
        self.last_collision = ""

    def lift_height(self, name: str) -> float:
        """How far a pick lifts ``name`` straight up: its height as it stands in its fixture (turned for the grasp)
        or as assembled, whichever is more, plus ``LIFT_EXTRA_M``, at least 5 cm. The assembled height alone left the
        gamepad's top shell and the stool's seat and stretcher in their 6-7 cm pockets, dragged over the walls by the
        transfer; where it is the larger, the plans keep the lifts (and the paths) they had."""
        vertices = np.asarray(self.problem.parts[name].vertices)
        standing = float(np.ptp(vertices @ self.pick_pose[name][2, :3]))
        return max(max(standing, float(np.ptp(vertices[:, 2]))) + LIFT_EXTRA_M, 0.05)

    def env(self, assembled, waiting) -> list:
        """Obstacles as ``(name, bodies)``: the table, the fixtures, the parts at the assembly area, the parts in
        their fixtures."""
        groups = [("table", [self.problem.table]), ("fixtures", list(self.fixture_bodies.values()))]
        if assembled:
            groups.append(("assembled parts", [self.problem.bodies[n].set_pose(np.eye(4)) for n in sorted(assembled)]))
        for n in sorted(waiting):
            groups.append((f"{n} in its fixture", [self.waiting_bodies[n]]))
        return groups

    def validity(
        self,
        arm: PandaArm,
        opening: float,
        env,
        other: tuple[PandaArm, np.ndarray, float] | None,
        carried: tuple[str, np.ndarray] | None,
    ) -> StateCheck:
        """A state validity test ``valid(q, diagnose=True)`` for ``arm`` with fingers opened ``opening``: joint
        limits, then the arm (and what it carries) against all obstacles in one broadphase query and against the
        other arm. With ``diagnose``, a collision is named in :attr:`last_collision` (one query per obstacle). Its
        :meth:`StateCheck.clearance` is the distance to what the other arm holds, which RRT-connect transits keep
        (:func:`planners.motion.required_clearance`)."""
        return StateCheck(self, arm, opening, env, other, carried)

    def cartesian(self, arm: PandaArm, q0: np.ndarray, offset: np.ndarray, valid) -> list[np.ndarray] | None:
        """Joint path moving the TCP by ``offset`` (world) in a straight line, IK seeded along the way."""
        start = arm.fk(q0)
        n = max(1, int(np.ceil(np.linalg.norm(offset) / CART_STEP_M)))
        path = [q0]
        for k in range(1, n + 1):
            q = arm.ik(translation(offset * k / n) @ start, [path[-1]], max_iters=60)
            if q is None or np.abs(q - path[-1]).max() > 0.3:
                self.last_collision = f"{arm.name}: no IK continuation {k}/{n} along the straight line"
                return None
            if not valid(q):
                return None
            path.append(q)
        if not path_valid(valid, path):  # the joint-space interpolation between the IK waypoints too
            self.last_collision = f"{arm.name}: collision between the straight line's waypoints ({self.last_collision})"
            return None
        return path

    def retreat(self, arm: PandaArm, q0: np.ndarray, offset: np.ndarray, valid) -> list[np.ndarray]:
        """Back off in a straight line (full, then half length); if neither is feasible stay put (the RRT that
        follows starts from here)."""
        for scale in (1.0, 0.5):
            path = self.cartesian(arm, q0, offset * scale, valid)
            if path is not None:
                return path
        return [q0]

    def descent(self, arm: PandaArm, tcp_grasp: np.ndarray, seeds, valid, tries: int = 8) -> list[np.ndarray] | None:
        """Straight-down approach to a grasp: IK at the grasp, then up to the pre-grasp, returned top-down. IK
        solutions from the given seeds and then from random ones are tried until one is collision-free with a
        collision-free straight line up. The random seeds come from a fixed generator, so a descent's outcome does
        not depend on what was planned before it (:func:`check_descents` tests exactly what the plan will do)."""
        rng = np.random.default_rng(0)
        candidates = [*seeds, *(rng.uniform(arm.lower, arm.upper) for _ in range(tries))]
        reason = f"{arm.name}: grasp pose out of reach"
        for seed in candidates:
            q = arm.ik(tcp_grasp, [seed])
            if q is None:
                continue
            if not valid(q):
                reason = self.last_collision
                continue
            up = self.cartesian(arm, q, np.array([0.0, 0.0, PREGRASP_M]), valid)
            if up is not None:
                return up[::-1]
            reason = self.last_collision
        self.last_collision = reason
        return None

    def regrasp(self, arm: PandaArm, start, q_grasp, tcp_grasp, valid, valid_in):
        """Joint paths from ``start`` to a pre-grasp and straight in to ``q_grasp`` (TCP ``tcp_grasp``): pre-grasps
        at 6, 3 and 1.5 cm back along the approach are tried; the last resort plans straight to the grasp.
        ``valid`` checks the transit (old opening), ``valid_in`` the approach (new opening). Returns (transit,
        approach) or None."""
        approach = tcp_grasp[:3, 2]
        for dist in (RETREAT_M, RETREAT_M / 2, RETREAT_M / 4):
            pre = translation(-approach * dist) @ tcp_grasp
            q_pre = arm.ik(pre, [q_grasp, start, *(self.rng.uniform(arm.lower, arm.upper) for _ in range(2))])
            if q_pre is None or not valid(q_pre) or not valid_in(q_pre):
                continue
            inn = self.cartesian(arm, q_pre, approach * dist, valid_in)
            if inn is None:
                continue
            if np.abs(inn[-1] - q_grasp).max() > 1e-3:  # another IK branch at the grasp: join it in joint space
                if not segment_valid(valid_in, inn[-1], q_grasp, RESOLUTION):
                    continue
            inn = [*inn[:-1], q_grasp] if np.abs(inn[-1] - q_grasp).max() <= 1e-3 else [*inn, q_grasp]
            mid = self.connect(arm, start, q_pre, valid)
            if mid is not None:
                return mid, inn
        mid = self.connect(arm, start, q_grasp, valid_in)
        return None if mid is None else ([start], mid)

    def connect(self, arm, start, goal, valid) -> list[np.ndarray] | None:
        if not valid(start):
            self.last_collision = f"start configuration invalid: {self.last_collision}"
            return None
        if not valid(goal):
            self.last_collision = f"goal configuration invalid: {self.last_collision}"
            return None
        at_start, at_goal = valid.clearance(start), valid.clearance(goal)

        def clear(q: np.ndarray) -> bool:  # valid, and clear of what the other arm holds
            return valid(q, False) and valid.clear_by(q, required_clearance(q, start, goal, at_start, at_goal))

        # a distance costs 25 collision tests: search with the collision test first, and with the clearance only
        # when that path comes too close (the toy car's first transfer: 0.9 mm from the chassis)
        path = None
        for check in (lambda q: valid(q, False), clear):
            for _ in range(RRT_TRIES):
                path = rrt_connect(arm, start, goal, check, self.rng, max_checks=RRT_CHECKS)
                if path is not None:
                    break
            if path is None or path_valid(clear, path):
                break
            path = None
        if path is None:
            self.last_collision = f"RRT-connect found no path in {RRT_TRIES} x {RRT_CHECKS} state checks"
        return path


def check_descents(
    problem: AssemblyProblem, steps: list[Step], planner: MotionPlanner, root: str, root_grasp: np.ndarray
) -> None:
    """Before any RRT: can every pick of this fixture layout be reached straight down, collision-free, with the
    other arm where it will be (the inserting arm at home for the first pick, the holding arm at each step's hold)?
    Raises :class:`PlanningError` naming the first that cannot (the same tests :func:`plan_motions` makes)."""
    inserter, holder = problem.inserter, problem.holder
    home = problem.workcell.home_q
    waiting = {s.part for s in steps}
    first = steps[0]
    inserter_home = (inserter, home, FINGER_MAX)
    valid = planner.validity(holder, first.grasp_h.finger_opening(), planner.env([], waiting), inserter_home, None)
    if planner.descent(holder, planner.pick_pose[root] @ root_grasp, [home, first.q_hold], valid) is None:
        raise PlanningError(f"motion: holder cannot descend onto {root} in its fixture ({planner.last_collision})")
    assembled = {root}
    for step in steps:
        grasp = np.linalg.inv(problem.T) @ step.grasp_m_pose
        picked = planner.env(assembled, waiting - {step.part})
        holder_at = (holder, step.q_hold, step.grasp_h.finger_opening())
        valid = planner.validity(inserter, step.grasp_m.finger_opening(), picked, holder_at, None)
        if planner.descent(inserter, planner.pick_pose[step.part] @ grasp, [home, step.q_insert[0]], valid) is None:
            raise PlanningError(f"motion: inserter cannot descend onto {step.part} ({planner.last_collision})")
        waiting.discard(step.part)
        assembled = assembled | {step.part}


def plan_motions(
    problem: AssemblyProblem,
    steps: list[Step],
    planner: MotionPlanner,
    root: str,
    root_grasp: np.ndarray,
    progress: bool,
) -> tuple[list[dict], list[list[dict]], dict]:
    """RRT-connect and straight-line joint paths for the whole plan: the setup segments (the holding arm brings the
    first part to the assembly area) and each step's segments (a regrasp where the holding grasp changes, the release
    of the part inserted before, then the pick, the carry and the insertion). Returns (setup, per step, statistics);
    raises :class:`PlanningError` naming the first motion that has no collision-free path."""
    script = _Script(problem, planner, waiting={root, *(s.part for s in steps)})
    setup = script.holder_picks(root, root_grasp, steps[0])
    per_step: list[list[dict]] = []
    prev: Step | None = None
    for step in tqdm(steps, desc="motions", disable=not progress, leave=False):
        segments: list[dict] = []
        if prev is None:
            start = (problem.workcell.home_q, step.grasp_m.finger_opening())
        else:
            if prev.held != step.held or prev.grasp_h is not step.grasp_h:
                segments += script.regrasp(prev, step)
            release, start = script.release(prev, step)
            segments.append(release)
        segments += script.pick_and_insert(step, start)
        per_step.append(segments)
        prev = step
    return setup, per_step, {"rrt_calls": script.rrt_calls}


class _Script:
    """The segments of one plan, planned in the order the arms move through them, and the scene they leave: the
    parts assembled, the parts still in their fixtures, the RRT-connect calls made."""

    def __init__(self, problem: AssemblyProblem, planner: MotionPlanner, waiting: set[str]):
        self.problem = problem
        self.planner = planner
        self.home = problem.workcell.home_q
        self.waiting = set(waiting)
        self.assembled: set[str] = set()
        self.rrt_calls = 0

    def found(self, path: list[np.ndarray] | None, what: str) -> list[np.ndarray]:
        if path is None:
            raise PlanningError(
                f"motion: no collision-free path for {what} (last collision: {self.planner.last_collision})"
            )
        return path

    def rrt(self, arm: PandaArm, start: np.ndarray, goal: np.ndarray, valid, what: str) -> list[np.ndarray]:
        self.rrt_calls += 1
        return self.found(self.planner.connect(arm, start, goal, valid), what)

    def segment(
        self, arm: str, kind: str, path, opening: float, carrying: str | None, other_arm: tuple[np.ndarray, float]
    ) -> dict:
        """A segment of ``arm`` ("holder" or "inserter") planned against the scene as it stands now;
        ``other_arm``: the other arm's joints and finger opening."""
        return segment_entry(arm, kind, path, opening, carrying, self.assembled, self.waiting, *other_arm)

    def holder_picks(self, root: str, grasp: np.ndarray, first: Step) -> list[dict]:
        """Setup, the inserting arm at home with its fingers open: the holding arm goes to the first part's fixture,
        descends, lifts the part and brings it to where the first step holds it. ``grasp``: TCP in the part's CAD
        frame."""
        planner, holder = self.planner, self.problem.holder
        opening = first.grasp_h.finger_opening()
        inserter_home = (self.problem.inserter, self.home, FINGER_MAX)
        other = inserter_home[1:]
        valid = planner.validity(holder, opening, planner.env(self.assembled, self.waiting), inserter_home, None)
        picked = planner.env(self.assembled, self.waiting - {root})
        valid_carrying = planner.validity(holder, opening, picked, inserter_home, (root, grasp))
        valid_empty = planner.validity(holder, opening, picked, inserter_home, None)
        down = self.found(
            planner.descent(holder, planner.pick_pose[root] @ grasp, [self.home, first.q_hold], valid_empty),
            f"holder descending onto {root} in its fixture",
        )
        segments = [
            self.segment(
                "holder",
                "to_pick",
                self.rrt(holder, self.home, down[0], valid, f"holder to {root}"),
                opening,
                None,
                other,
            )
        ]
        self.waiting.discard(root)
        up = self.found(
            planner.cartesian(holder, down[-1], np.array([0, 0, planner.lift_height(root)]), valid_carrying),
            f"holder lifting {root}",
        )
        segments.append(self.segment("holder", "approach", down, opening, None, other))
        segments.append(self.segment("holder", "lift", up, opening, root, other))
        transfer = self.rrt(
            holder, up[-1], first.q_hold, valid_carrying, f"holder bringing {root} to the assembly area"
        )
        segments.append(self.segment("holder", "transfer", transfer, opening, root, other))
        self.assembled.add(root)
        return segments

    def regrasp(self, prev: Step, step: Step) -> list[dict]:
        """Between ``prev`` and ``step``, whose holding grasps differ, while the inserting arm still holds the part
        it just inserted: the holding arm opens to its pre-grasp width, backs off, moves to a pre-grasp on the new
        grasp and goes straight in."""
        planner, holder = self.planner, self.problem.holder
        env = planner.env(self.assembled, self.waiting)
        inserter_at = (self.problem.inserter, prev.q_insert[-1], prev.grasp_m.finger_opening())
        other = inserter_at[1:]
        # Assembly-v1 opens the regrasping hand to at least REGRASP_OPEN_M: the paths are checked, and written, so
        opening_before = max(REGRASP_OPEN_M, prev.grasp_h.finger_opening())
        opening = max(REGRASP_OPEN_M, step.grasp_h.finger_opening())
        valid = planner.validity(holder, opening_before, env, inserter_at, None)
        valid_approach = planner.validity(holder, opening, env, inserter_at, None)
        back = planner.retreat(holder, prev.q_hold, -prev.grasp_h_pose[:3, 2] * RETREAT_M, valid)
        self.rrt_calls += 1
        transit, approach = self.found(
            planner.regrasp(holder, back[-1], step.q_hold, step.grasp_h_pose, valid, valid_approach),
            f"holder regrasp onto {step.held}",
        )
        return [
            self.segment("holder", "regrasp", back + transit[1:], opening_before, None, other),
            self.segment("holder", "approach", approach, opening, None, other),
        ]

    def release(self, prev: Step, step: Step) -> tuple[dict, tuple[np.ndarray, float]]:
        """The inserting arm opens and backs off along its approach, leaving the part ``prev`` inserted, the holding
        arm where ``step`` holds. Returns the segment and where it leaves the inserting arm (joints, finger
        opening)."""
        planner, inserter = self.planner, self.problem.inserter
        env = planner.env(self.assembled, self.waiting)
        opening = prev.grasp_m.finger_opening()
        holder_at = (self.problem.holder, step.q_hold, step.grasp_h.finger_opening())
        valid = planner.validity(inserter, opening, env, holder_at, None)
        back = planner.retreat(inserter, prev.q_insert[-1], -prev.grasp_m_pose[:3, 2] * RETREAT_M, valid)
        return self.segment("inserter", "release", back, opening, None, holder_at[1:]), (back[-1], opening)

    def pick_and_insert(self, step: Step, start: tuple[np.ndarray, float]) -> list[dict]:
        """From ``start`` (joints, finger opening; the fingers open to this pick's width at the pre-grasp), the
        inserting arm goes to the part's fixture, descends, lifts the part, carries it to the pre-insertion pose and
        inserts it."""
        planner, inserter = self.planner, self.problem.inserter
        q_from, opening_from = start
        grasp = np.linalg.inv(self.problem.T) @ step.grasp_m_pose  # the inserting grasp used, in the CAD frame
        opening = step.grasp_m.finger_opening()
        holder_at = (self.problem.holder, step.q_hold, step.grasp_h.finger_opening())
        other = holder_at[1:]
        valid = planner.validity(inserter, opening_from, planner.env(self.assembled, self.waiting), holder_at, None)
        picked = planner.env(self.assembled, self.waiting - {step.part})
        valid_empty = planner.validity(inserter, opening, picked, holder_at, None)
        valid_carrying = planner.validity(inserter, opening, picked, holder_at, (step.part, grasp))
        down = self.found(
            planner.descent(inserter, planner.pick_pose[step.part] @ grasp, [self.home, step.q_insert[0]], valid_empty),
            f"descending onto {step.part}",
        )
        to_pick = self.rrt(inserter, q_from, down[0], valid, f"inserter to {step.part}")
        segments = [self.segment("inserter", "to_pick", to_pick, opening_from, None, other)]
        self.waiting.discard(step.part)
        up = self.found(
            planner.cartesian(inserter, down[-1], np.array([0, 0, planner.lift_height(step.part)]), valid_carrying),
            f"lifting {step.part}",
        )
        segments.append(self.segment("inserter", "approach", down, opening, None, other))
        segments.append(self.segment("inserter", "lift", up, opening, step.part, other))
        transfer = self.rrt(
            inserter, up[-1], step.q_insert[0], valid_carrying, f"carrying {step.part} to its pre-insertion pose"
        )
        segments.append(self.segment("inserter", "transfer", transfer, opening, step.part, other))
        if not path_valid(valid_carrying, step.q_insert):
            raise PlanningError(
                f"motion: the insertion of {step.part} collides with the workcell ({planner.last_collision})"
            )
        segments.append(self.segment("inserter", "insert", step.q_insert, opening, step.part, other))
        self.assembled.add(step.part)
        return segments
