"""The dual-arm check of assembly by disassembly (:mod:`planners.sequence`): for one part going in along one
straight line, a grasp pair and both arms' configurations. The inserting gripper clear of the rest along the whole
straight-line path and off the section that goes in, the holding gripper clear of everything, both arms reachable by
IK at the pre-insertion and inserted poses and collision-free against parts, table and each other; and, between two
steps whose holding grasps differ, the regrasp clear of the inserting arm.
"""

from __future__ import annotations

from dataclasses import dataclass

import fcl
import numpy as np

from mani_assembly.geometry.collide import Body, collides, group_manager, rigid_inverse, sweep_clear, translation
from planners.grasps import flipped, gripper_body
from planners.motion import path_states
from planners.problem import AssemblyProblem, Step
from planners.robot import PandaArm, seed_list

CONTACT_MARGIN_M = 0.003
"""The inserting gripper's contacts stay this far from every other part (it does not touch the section going in)."""
WAYPOINT_M = 0.005
MAX_JOINT_JUMP = 0.25
HOLDING_GRASPS_TRIED = 24
"""Holding grasps tried per check, the ones that clear the whole assembly first."""


@dataclass
class GraspPair:
    """What the dual-arm check found for one insertion: the grasp (index) each arm takes, the inserting arm's joint
    path and inserted TCP pose, the holding arm's joints and TCP pose (world)."""

    k_insert: int  # index into the moving part's grasps
    q_insert: list[np.ndarray]  # pre-insertion -> inserted
    insert_pose: np.ndarray
    k_hold: int  # index into the held part's grasps
    q_hold: np.ndarray
    hold_pose: np.ndarray


class DualArmCheck:
    """The dual-arm checks of one problem, with what they find cached per problem: IK of the holding grasps and of
    the insertion paths, the inserting grasps that clear a path, the sweeps of the part against the holding gripper
    and arm, the states of each insertion path."""

    def __init__(self, problem: AssemblyProblem):
        self.problem = problem
        self.grasps = problem.grasps
        self.inserter: PandaArm = problem.inserter
        self.holder: PandaArm = problem.holder
        self._clear_all: dict = {}
        self._hold_ik: dict = {}
        self._insert_ik: dict = {}
        self._good_m: dict = {}
        self._gripper_sweeps: dict = {}  # (part, held, holding grasp, removal, length) -> clear of the gripper
        self._arm_sweeps: dict = {}  # (part, holding arm's q, opening, removal, length) -> clear of the holding arm
        self._states: dict = {}  # insertion paths' check configurations and whether they clear the subassembly

    def grasp_pair(
        self,
        part: str,
        direction: np.ndarray,
        length: float,
        rest: frozenset,
        held: str,
        prefer: tuple[str, int] | None,
        banned: frozenset = frozenset(),
    ) -> tuple[GraspPair | None, str]:
        """A grasp pair and both arms' configurations for inserting ``part`` along ``direction`` into ``rest``, held
        by the holding arm on ``held``, and ""; or None and why there is none. ``prefer``: (part, grasp) the
        holding arm holds already, tried first; ``banned``: holding grasps not to try."""
        self.problem.stats.dual_arm_checks += 1
        rest_mgr = self.problem.manager(rest)  # includes the table
        good_m = self.inserting_grasps(part, rest, direction, length, rest_mgr)
        if not good_m:
            return None, "no inserting grasp clears the subassembly along the path"
        holding = self.holding_order(held, prefer, banned)[:HOLDING_GRASPS_TRIED]
        return _GraspPairs(self, part, direction, length, rest, held, rest_mgr, good_m).first(holding)

    def holding_order(self, held: str, prefer: tuple[str, int] | None, banned: frozenset) -> list[int]:
        """The holding grasps on ``held`` in the order tried: the one held already (``prefer``), then those that
        clear the *whole* assembly (they can be kept for every later step: no regrasp), then the others."""
        clear_all = self.clears_assembly(held)
        order = [
            k for k in sorted(range(len(self.grasps[held])), key=lambda k: (not clear_all[k], k)) if k not in banned
        ]
        if prefer is not None and prefer[0] == held and prefer[1] in order:
            order.remove(prefer[1])
            order.insert(0, prefer[1])
        return order

    def arm_clear(self, arm: PandaArm, q: np.ndarray, opening: float, obstacles, others=()) -> bool:
        arm.set_config(q, opening)
        if collides(arm.manager, obstacles):
            return False
        return not any(collides(arm.manager, o) for o in others)

    def clears_assembly(self, held: str) -> list[bool]:
        """Per grasp on ``held``: is the gripper clear of every other part of the fully assembled state?"""
        if held not in self._clear_all:
            others = self.problem.manager([n for n in self.problem.names if n != held])
            self._clear_all[held] = [
                not collides(gripper_body(self.problem.T @ g.pose, g.finger_opening()).manager, others)
                for g in self.grasps[held]
            ]
        return self._clear_all[held]

    def hold_config(self, held: str, k: int, obstacles) -> tuple[np.ndarray, np.ndarray] | None:
        """IK (cached) and collision check of the holding arm for grasp ``k`` on ``held`` (either finger order)."""
        g = self.grasps[held][k]
        key = (held, k)
        if key not in self._hold_ik:
            sols = []
            for pose in (g.pose, flipped(g.pose)):
                target = self.problem.T @ pose
                q = self.holder.ik(target, seed_list(self.problem.rng, self.holder, [], n_random=3))
                if q is not None:
                    sols.append((q, target))
            self._hold_ik[key] = sols
        for q, target in self._hold_ik[key]:
            if self.arm_clear(self.holder, q, g.finger_opening(), obstacles):
                return q, target
        return None

    def insert_path(self, part: str, k: int, direction: np.ndarray, length: float) -> list:
        """IK along the straight insertion path (pre-insertion -> inserted) for grasp ``k``, both finger orders."""
        key = (part, k, tuple(np.round(direction, 6)), round(length, 6))
        if key not in self._insert_ik:
            g = self.grasps[part][k]
            sols = []
            n = max(2, int(np.ceil(length / WAYPOINT_M)) + 1)
            for pose in (g.pose, flipped(g.pose)):
                target = self.problem.T @ pose
                waypoints = [translation(direction * (-length * (1 - s))) @ target for s in np.linspace(0, 1, n)]
                # direction is the insertion direction: the pre-insertion pose is back along it
                q = self.inserter.ik(waypoints[0], seed_list(self.problem.rng, self.inserter, [], n_random=3))
                path = [q] if q is not None else None
                for w in waypoints[1:]:
                    if path is None:
                        break
                    qn = self.inserter.ik(w, [path[-1]], max_iters=50)
                    if qn is None or np.abs(qn - path[-1]).max() > MAX_JOINT_JUMP:
                        path = None
                        break
                    path.append(qn)
                if path is not None:
                    sols.append((path, waypoints, target))
            self._insert_ik[key] = sols
        return self._insert_ik[key]

    def inserting_grasps(self, part: str, rest: frozenset, direction: np.ndarray, length: float, rest_mgr) -> list[int]:
        """Grasps on ``part`` (cached per path) whose contacts stay off the other parts and whose gripper clears the
        rest along the whole straight path; the cheap tests (fixture depth, contact probes) go first."""
        key = (part, rest, tuple(np.round(direction, 6)), round(length, 6))
        if key in self._good_m:
            return self._good_m[key]
        removal = -direction
        probe = Body([fcl.Sphere(CONTACT_MARGIN_M)])
        good = []
        for k, g in enumerate(self.grasps[part]):
            if self.problem.depth(part, k) is None:
                continue
            contacts = g.contacts @ self.problem.T[:3, :3].T + self.problem.T[:3, 3]
            if any(collides(probe.set_pose(translation(c)).manager, rest_mgr) for c in contacts):
                continue
            gb = gripper_body(self.problem.T @ g.pose, g.finger_opening())
            ok, _, _ = sweep_clear(gb, rest_mgr, self.problem.T @ g.pose, removal, length, 0.002)
            if ok:
                good.append(k)
        self._good_m[key] = good
        return good

    def insert_clear(
        self, part: str, path, target_m: np.ndarray, opening: float, rest: frozenset, rest_mgr, holder_mgr
    ) -> bool:
        """The whole insertion joint path, at the configurations the plan check uses (:func:`path_states`): the
        inserting arm clear of the subassembly, table and holding arm, and the part, where FK puts it, clear of the
        holding arm and (beyond the touching tolerance) of the subassembly."""
        part_body = self.problem.bodies[part]
        key = (id(path), rest)
        if key not in self._states:
            to_part = rigid_inverse(target_m)
            self._states[key] = (path, [(q, self.inserter.fk(q) @ to_part) for q in path_states(path)], None)
        _, states, rest_ok = self._states[key]
        try:
            if rest_ok is None:  # against the subassembly and table: the same for every holding grasp
                rest_ok = True
                for q, pose in states:
                    self.inserter.set_config(q, opening)
                    part_body.set_pose(pose)
                    if collides(self.inserter.manager, rest_mgr) or collides(part_body.manager, rest_mgr):
                        rest_ok = False
                        break
                self._states[key] = (path, states, rest_ok)
            if not rest_ok:
                return False
            for q, pose in states:
                self.inserter.set_config(q, opening)
                part_body.set_pose(pose)
                if collides(self.inserter.manager, holder_mgr) or collides(part_body.manager, holder_mgr):
                    return False
            return True
        finally:
            part_body.set_pose(np.eye(4))

    def regrasp_clear(self, earlier: Step, later: Step) -> bool:
        """Between two steps whose holding grasps differ, the holding arm moves to ``later``'s grasp while the
        inserting arm is still at ``earlier``'s inserted configuration: those two must not collide."""
        self.inserter.set_config(earlier.q_insert[-1], earlier.grasp_m.finger_opening())
        self.holder.set_config(later.q_hold, later.grasp_h.finger_opening())
        return not collides(self.holder.manager, self.inserter.manager)


class _GraspPairs:
    """One dual-arm check: the holding grasps tried in turn, each against the inserting grasps that clear the path.
    What does not depend on the holding grasp (the other parts' manager, the inserting grippers, the inserting arm's
    sampled states against the subassembly) is found once per check, not once per holding grasp."""

    def __init__(
        self,
        check: DualArmCheck,
        part: str,
        direction: np.ndarray,
        length: float,
        rest: frozenset,
        held: str,
        rest_mgr: fcl.DynamicAABBTreeCollisionManager,
        good_m: list[int],
    ):
        problem = check.problem
        self.check = check
        self.problem = problem
        self.part, self.direction, self.length, self.rest, self.held = part, direction, length, rest, held
        self.removal = -direction  # the disassembly direction
        self.rest_mgr = rest_mgr
        self.good_m = good_m
        self.part_body = problem.bodies[part]
        self.reason = "no holding grasp reachable and collision-free"
        self.root = len(rest) == 1  # the holding arm picks the first part from its fixture with this grasp
        self.others_mgr = group_manager([problem.bodies[n] for n in rest if n != held])
        self.grippers_m = {km: gripper_body(np.eye(4), problem.grasps[part][km].finger_opening()) for km in good_m}
        self.samples: dict = {}

    def first(self, holding: list[int]) -> tuple[GraspPair | None, str]:
        """The first pair over the holding grasps ``holding``, in order, and ""; or None and why there is none."""
        for kh in holding:
            hold = self.hold(kh)
            if hold is not None:
                pair = self.insertion(kh, *hold)
                if pair is not None:
                    return pair, ""
        return None, self.reason

    def hold(self, kh: int) -> tuple[np.ndarray, np.ndarray, fcl.DynamicAABBTreeCollisionManager] | None:
        """The holding arm on grasp ``kh`` (joints, TCP pose, its collision manager so posed), or None: at the first
        part, a grasp no fixture exposes; the gripper in another part or on the moving part's path; the arm out of
        reach, in collision, or on the moving part's path."""
        check, problem, part, held, removal, length = (
            self.check,
            self.problem,
            self.part,
            self.held,
            self.removal,
            self.length,
        )
        gh = problem.grasps[held][kh]
        if self.root and problem.depth(held, kh) is None:
            return None
        ghb = gripper_body(problem.T @ gh.pose, gh.finger_opening())
        if collides(ghb.manager, self.others_mgr):
            return None
        # the part's path against the holding gripper, then against the holding arm: the same sweeps come back at
        # other nodes (another subassembly, the same part, direction and length), so they are cached by their
        # exact inputs
        key = (part, held, kh, removal.tobytes(), length)
        if key not in check._gripper_sweeps:
            check._gripper_sweeps[key] = sweep_clear(self.part_body, ghb.manager, np.eye(4), removal, length, 0.002)[0]
            self.part_body.set_pose(np.eye(4))
        if not check._gripper_sweeps[key]:
            return None
        hold = check.hold_config(held, kh, problem.manager([n for n in self.rest if n != held]))
        if hold is None:
            return None
        q_h, target_h = hold
        holder_mgr = check.holder.set_config(q_h, gh.finger_opening()).manager
        key = (part, q_h.tobytes(), gh.finger_opening(), removal.tobytes(), length)
        if key not in check._arm_sweeps:
            check._arm_sweeps[key] = sweep_clear(self.part_body, holder_mgr, np.eye(4), removal, length, 0.002)[0]
            self.part_body.set_pose(np.eye(4))
        if not check._arm_sweeps[key]:
            self.reason = "the moving part hits the holding arm on its path"
            return None
        return q_h, target_h, holder_mgr

    def insertion(
        self, kh: int, q_h: np.ndarray, target_h: np.ndarray, holder_mgr: fcl.DynamicAABBTreeCollisionManager
    ) -> GraspPair | None:
        """The first inserting grasp and insertion path that clear the subassembly and the holding arm on grasp
        ``kh`` at ``q_h``, with fixtures for both grasps where they are needed."""
        check, problem, part, part_body = self.check, self.problem, self.part, self.part_body
        gh = problem.grasps[self.held][kh]
        for km in self.good_m:
            gm = problem.grasps[part][km]
            for j, (path, waypoints, target_m) in enumerate(check.insert_path(part, km, self.direction, self.length)):
                states, ok = self.sampled(km, j, path, waypoints, target_m, gm.finger_opening())
                if ok:  # clear of the subassembly: now the holding arm, at every sampled state
                    for q, pose, w in states:
                        check.inserter.set_config(q, gm.finger_opening())
                        part_body.set_pose(pose)
                        gbm = self.grippers_m[km].set_pose(w)
                        if (
                            collides(check.inserter.manager, holder_mgr)
                            or collides(part_body.manager, holder_mgr)
                            or collides(gbm.manager, holder_mgr)
                        ):
                            ok = False
                            break
                part_body.set_pose(np.eye(4))
                check.holder.set_config(q_h, gh.finger_opening())
                if not ok:
                    self.reason = "the inserting arm collides with the subassembly or the holding arm"
                if ok and problem.fixture(part, km) is None:
                    ok, self.reason = False, "no fixture holds the part stably for a reachable inserting grasp"
                if ok and self.root and problem.fixture(self.held, kh) is None:
                    ok, self.reason = False, "no fixture holds the first part stably for the holding grasp"
                if ok:
                    ok = check.insert_clear(
                        part, path, target_m, gm.finger_opening(), self.rest, self.rest_mgr, holder_mgr
                    )
                    if not ok:
                        self.reason = "the inserting arm collides with the subassembly or the holding arm"
                if ok:
                    return GraspPair(km, path, target_m, kh, q_h, target_h)
        return None

    def sampled(self, km: int, j: int, path, waypoints, target_m, opening: float) -> tuple[list, bool]:
        """The states of insertion path ``j`` of grasp ``km`` checked against the holding arm (about 7 of its
        waypoints: joints, part pose, TCP pose), and whether the inserting arm clears the subassembly at all of
        them: that does not depend on the holding grasp, so it is found once per check, not once per holding
        grasp."""
        if (km, j) not in self.samples:
            every = max(1, len(path) // 6)
            to_part = rigid_inverse(target_m)
            states = [
                (q, w @ to_part, w)
                for q, w in zip(path[::every] + [path[-1]], waypoints[::every] + [waypoints[-1]], strict=True)
            ]
            clear = True
            for q, _, _ in states:
                if collides(self.check.inserter.set_config(q, opening).manager, self.rest_mgr):
                    clear = False
                    break
            self.samples[km, j] = (states, clear)
        return self.samples[km, j]
