"""Assembly by disassembly (ASAP-style tree search) with path, stability and dual-arm checks.

From the assembled state, a node is the set of parts still assembled. An action removes one part along a straight
line; it is kept when (1) the **path check** passes (FCL sweep of the part's exact mesh against the others' exact
meshes, conservative advancement with blind steps of :data:`PATH_STEP_M`; touching and sliding allowed, penetration
deeper than the two parts' size-scaled tolerances is not, :mod:`mani_assembly.geometry.mesh_bvh`);
(2) the **stability check** passes (the remaining parts, held by the holding arm's grasp on one of them, stay put in
SAPIEN); (3) the **dual-arm check** passes (a grasp pair: the inserting gripper clear of the rest along the whole
straight-line path and off the section that goes in, the holding gripper clear of everything, both arms reachable by
IK at the pre-insertion and inserted poses and collision-free against parts, table and each other). Depth-first
search with an evaluation budget (a count, so the result does not depend on the machine's load; a CPU-time limit is
only a safety net that raises :class:`planners.motion.SafetyLimitError`); the reversed action list is the assembly
sequence.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import fcl
import numpy as np

from mani_assembly.geometry.collide import (
    Body,
    collides,
    group_manager,
    mesh_body,
    removal_length,
    rigid_inverse,
    shrunk_hulls,
    sweep_clear,
    translation,
)
from planners.fixtures import Fixture, FixtureError, build_fixture, fixture_depth
from planners.grasps import Grasp, collision_free_grasps, flipped, gripper_body
from planners.motion import CpuDeadline, SafetyLimitError, path_states
from planners.parts import PartGeom
from planners.robot import PandaArm, seed_list
from planners.stability import simulate_held, use_pcm
from planners.workcell import Workcell

APPROACH_M = 0.02
"""The pre-insertion pose is this far beyond the point where the part is wholly clear of the subassembly."""
PATH_STEP_M = 0.0002
"""Largest blind step of the path check: below half the 0.5 mm joint clearance."""
CONTACT_MARGIN_M = 0.003
"""The inserting gripper's contacts stay this far from every other part (it does not touch the section going in)."""
WAYPOINT_M = 0.005
MAX_JOINT_JUMP = 0.25
N_GRASPS = 64
N_SPREAD = 32
"""Grasps per part added, beyond the first N_GRASPS, spread over the whole part (:func:`collision_free_grasps`),
when the search with N_GRASPS fails in every orientation."""
UPWARD_Z = 0.2
"""An insertion whose direction rises more than this (z component, world) counts as upward: tried last."""
CHECK_ORDER = ("path", "stability", "dual_arm", "budget")
MAX_HOLDERS = 4
GRASP_RETRIES = 3
"""Holding grasps tried per (part, direction, holder) when the subtree below fails (backtracking over grasps)."""
SEARCH_CPU_SECONDS = 120.0
"""The search's CPU-time safety net when it is given no deadline (the planner gives it ``--time-limit``'s)."""


@dataclass
class SearchStats:
    evaluations: int = 0  # (part, direction) candidates tried
    path_checks: int = 0
    path_queries: int = 0
    stability_sims: int = 0
    dual_arm_checks: int = 0
    deepest: int = 0
    deepest_failure: dict = field(default_factory=dict)
    seconds: float = 0.0


@dataclass
class Step:
    """One assembly step (the inverse of one disassembly action), all poses in the world frame."""

    part: str
    direction: np.ndarray  # insertion direction (unit, world): the part moves along it onto its assembled pose
    length: float  # removal length + approach, m
    into: frozenset  # the parts already assembled when this part goes in
    held: str
    grasp_m: Grasp
    grasp_m_pose: np.ndarray  # TCP pose (world) at the inserted pose
    q_insert: list[np.ndarray]  # inserter joint path, pre-insertion -> inserted
    grasp_h: Grasp
    grasp_h_pose: np.ndarray  # TCP pose (world)
    q_hold: np.ndarray
    stability: dict


class AssemblyProblem:
    """Parts posed in the world (at the assembly area, in one orientation), with the workcell and grasp sets."""

    def __init__(
        self,
        parts: list[PartGeom],
        workcell: Workcell,
        orientation: np.ndarray,
        seed: int = 0,
        shared: dict | None = None,
        n_spread: int = 0,
        allow_upward: bool = True,
    ):
        """``shared``: a dict kept across the orientations tried for one assembly; what does not depend on the
        orientation (shrunk collision hulls, grasp sets, CAD-frame bodies, fixtures) is computed once into it.
        ``n_spread``: grasps per part kept beyond the first :data:`N_GRASPS`, spread over the whole part.
        ``allow_upward``: False forbids upward insertions (:meth:`actions`)."""
        shared = {} if shared is None else shared
        self.parts = {p.name: p for p in parts}
        self.names = [p.name for p in parts]
        self.workcell = workcell
        self.orientation = np.asarray(orientation, dtype=np.float64)  # 3x3 rotation applied to the CAD frame
        self.T = workcell.assembly_pose.copy()
        self.T[:3, :3] = workcell.assembly_pose[:3, :3] @ self.orientation
        # keep the assembly's lowest point where it would be unrotated, so the table stays out of the way
        cad_v = np.concatenate([p.vertices for p in parts])
        centre = 0.5 * (cad_v.min(axis=0) + cad_v.max(axis=0))
        self.T[:3, 3] = workcell.assembly_pose[:3, 3] - self.T[:3, :3] @ centre
        self.world_pieces = {n: [p @ self.T[:3, :3].T + self.T[:3, 3] for p in g.pieces] for n, g in self.parts.items()}
        self.world_verts = {n: np.concatenate(v) for n, v in self.world_pieces.items()}
        if "hulls" not in shared:
            shared["hulls"] = {n: shrunk_hulls(self.parts[n].pieces) for n in self.names}
            shared["tolerance"] = {n: self.parts[n].tolerance() for n in self.names}
            shared["cad_bodies"] = {
                n: mesh_body(*self.parts[n].welded(), tolerance=shared["tolerance"][n]) for n in self.names
            }
        self.hulls = shared["hulls"]  # convex pieces: fixtures and parts waiting in them
        self.tolerance = shared["tolerance"]
        # parts against parts: exact meshes (holes stay holes, touching is not colliding)
        self.bodies = {
            n: mesh_body(*self.parts[n].welded(), transform=self.T, tolerance=self.tolerance[n]) for n in self.names
        }
        self.cad_bodies = shared["cad_bodies"]
        self.volume = {n: float(self.parts[n].mesh.volume) for n in self.names}
        self.com = {n: self.T[:3, :3] @ self.parts[n].mesh.center_mass + self.T[:3, 3] for n in self.names}
        self.pcm = use_pcm([p.pieces_source for p in parts])
        self.rng = np.random.default_rng(seed)
        if shared.get("grasps_spread") != n_spread:
            shared["grasps_spread"] = n_spread
            shared["grasps"] = {
                n: collision_free_grasps(
                    self.parts[n].mesh,
                    self.cad_bodies[n],
                    np.random.default_rng(seed + k),
                    N_GRASPS,
                    n_spread=n_spread,
                    prefer=lambda g, mesh=self.parts[n].mesh: fixture_depth(mesh, g),
                )
                for k, n in enumerate(self.names)
            }
        self.grasps = shared["grasps"]
        self.table = workcell.table_body()
        self.inserter: PandaArm = workcell.arms["inserter"]
        self.holder: PandaArm = workcell.arms["holder"]
        self.stats = SearchStats()
        self.allow_upward = allow_upward
        self._path_cache: dict = {}
        self._stab_cache: dict = {}
        self._hold_ik: dict = {}
        self._insert_ik: dict = {}
        self._fixtures: dict = shared.setdefault("fixtures", {})  # CAD frame: the same in every orientation
        self._fixture_depth: dict = shared.setdefault("fixture_depth", {})
        self._outlines: dict = shared.setdefault("fixture_outlines", {})  # per part: pocket outlines by orientation
        self._clear_all: dict = {}
        self._good_m: dict = {}
        self._gripper_sweeps: dict = {}  # (part, held, holding grasp, removal, length) -> clear of the gripper
        self._arm_sweeps: dict = {}  # (part, holding arm's q, opening, removal, length) -> clear of the holding arm
        self._states: dict = {}  # insertion paths' check configurations and whether they clear the subassembly

    def fixture(self, part: str, k: int) -> Fixture | None:
        """The verified fixture for grasp ``k`` on ``part`` (cached), or None if none holds it stably."""
        key = (part, k)
        if key not in self._fixtures:
            g = self.grasps[part][k]
            try:
                self._fixtures[key] = build_fixture(
                    part,
                    self.parts[part].mesh,
                    self.parts[part].pieces,
                    g,
                    hulls=self.hulls[part],
                    outlines=self._outlines.setdefault(part, {}),
                )
            except FixtureError:
                self._fixtures[key] = None
        return self._fixtures[key]

    # --- geometry helpers -----------------------------------------------------------------------------------
    def manager(self, names) -> fcl.DynamicAABBTreeCollisionManager:
        for n in names:
            self.bodies[n].set_pose(np.eye(4))
        return group_manager([self.bodies[n] for n in names] + [self.table])

    def directions(self, part: str, rest: frozenset) -> list[np.ndarray]:
        """±x, ±y, ±z (world) first, then contact normals of the part against the rest (from FCL nearest points)."""
        dirs = [np.array(v, dtype=np.float64) for v in ([0, 0, 1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0])]
        dirs.append(np.array([0.0, 0.0, -1.0]))
        request = fcl.DistanceRequest(enable_nearest_points=True)
        body = self.bodies[part].set_pose(np.eye(4))
        for other in sorted(rest):
            ob = self.bodies[other].set_pose(np.eye(4))
            for oa in body.objects:
                for obb in ob.objects:
                    res = fcl.DistanceResult()
                    d = fcl.distance(oa, obb, request, res)
                    if 0 < d < 2 * (body.tolerance + ob.tolerance) + 1e-4:
                        n = np.asarray(res.nearest_points[0]) - np.asarray(res.nearest_points[1])
                        if np.linalg.norm(n) > 1e-9:
                            n = n / np.linalg.norm(n)
                            if all(n @ e < 0.996 for e in dirs):
                                dirs.append(n)
        return dirs

    def path_clear(self, part: str, rest: frozenset, direction: np.ndarray) -> tuple[bool, float]:
        key = (part, rest, tuple(np.round(direction, 6)))
        if key not in self._path_cache:
            self.stats.path_checks += 1
            length = removal_length(self.world_verts[part], [q for n in rest for q in self.world_pieces[n]], direction)
            length += 0.001
            fixed = self.manager(rest)
            ok, _, queries = sweep_clear(self.bodies[part], fixed, np.eye(4), direction, length, PATH_STEP_M)
            self.bodies[part].set_pose(np.eye(4))
            self.stats.path_queries += queries
            self._path_cache[key] = (ok, length)
        return self._path_cache[key]

    def stable(self, parts: frozenset, held: str) -> tuple[bool, dict]:
        key = (parts, held)
        if key not in self._stab_cache:
            if len(parts) == 1:
                self._stab_cache[key] = (True, {})
            else:
                self.stats.stability_sims += 1
                res = simulate_held({n: self.world_pieces[n] for n in sorted(parts)}, held, pcm=self.pcm)
                info = {"held": held, "max_settle_m": round(max(res.displacement_m.values()), 6)}
                if not res.stable:
                    info["falls"] = res.worst
                self._stab_cache[key] = (res.stable, info)
        return self._stab_cache[key]

    # --- dual-arm check --------------------------------------------------------------------------------------
    def arm_clear(self, arm: PandaArm, q: np.ndarray, opening: float, obstacles, others=()) -> bool:
        arm.set_config(q, opening)
        if collides(arm.manager, obstacles):
            return False
        return not any(collides(arm.manager, o) for o in others)

    def clears_assembly(self, held: str) -> list[bool]:
        """Per grasp on ``held``: is the gripper clear of every other part of the fully assembled state?"""
        if held not in self._clear_all:
            others = self.manager([n for n in self.names if n != held])
            self._clear_all[held] = [
                not collides(gripper_body(self.T @ g.pose, g.finger_opening()).manager, others)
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
                target = self.T @ pose
                q = self.holder.ik(target, seed_list(self.rng, self.holder, [], n_random=3))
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
                target = self.T @ pose
                waypoints = [translation(direction * (-length * (1 - s))) @ target for s in np.linspace(0, 1, n)]
                # direction is the insertion direction: the pre-insertion pose is back along it
                q = self.inserter.ik(waypoints[0], seed_list(self.rng, self.inserter, [], n_random=3))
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

    def depth(self, part: str, k: int) -> float | None:
        """Fixture pocket depth for grasp ``k`` on ``part`` (cached; None: no fixture can expose this grasp)."""
        key = (part, k)
        if key not in self._fixture_depth:
            self._fixture_depth[key] = fixture_depth(self.parts[part].mesh, self.grasps[part][k])
        return self._fixture_depth[key]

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
            if self.depth(part, k) is None:
                continue
            contacts = g.contacts @ self.T[:3, :3].T + self.T[:3, 3]
            if any(collides(probe.set_pose(translation(c)).manager, rest_mgr) for c in contacts):
                continue
            gb = gripper_body(self.T @ g.pose, g.finger_opening())
            ok, _, _ = sweep_clear(gb, rest_mgr, self.T @ g.pose, removal, length, 0.002)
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
        part_body = self.bodies[part]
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

    def dual_arm(
        self,
        part: str,
        direction: np.ndarray,
        length: float,
        rest: frozenset,
        held: str,
        prefer,
        banned: frozenset = frozenset(),
    ):
        """Find a grasp pair and both arms' configurations for inserting ``part`` along ``direction`` into ``rest``."""
        self.stats.dual_arm_checks += 1
        rest_mgr = self.manager(rest)  # includes the table
        part_body = self.bodies[part]
        removal = -direction  # the disassembly direction
        good_m = self.inserting_grasps(part, rest, direction, length, rest_mgr)
        if not good_m:
            return None, "no inserting grasp clears the subassembly along the path"
        # holding grasps that clear the *whole* assembly first: they can be kept for every later step (no regrasp)
        clear_all = self.clears_assembly(held)
        holder_order = [
            k for k in sorted(range(len(self.grasps[held])), key=lambda k: (not clear_all[k], k)) if k not in banned
        ]
        if prefer is not None and prefer[0] == held and prefer[1] in holder_order:
            holder_order.remove(prefer[1])
            holder_order.insert(0, prefer[1])
        reason = "no holding grasp reachable and collision-free"
        root = len(rest) == 1  # the holding arm picks the first part from its fixture with this grasp
        others_mgr = group_manager([self.bodies[n] for n in rest if n != held])
        grippers_m = {km: gripper_body(np.eye(4), self.grasps[part][km].finger_opening()) for km in good_m}
        samples: dict = {}

        def sampled(km: int, j: int, path, waypoints, target_m, opening: float) -> tuple[list, bool]:
            """The states of insertion path ``j`` of grasp ``km`` checked against the holding arm (about 7 of its
            waypoints: joints, part pose, TCP pose), and whether the inserting arm clears the subassembly at all of
            them: that does not depend on the holding grasp, so it is found once per call, not once per holding
            grasp."""
            if (km, j) not in samples:
                every = max(1, len(path) // 6)
                to_part = rigid_inverse(target_m)
                states = [
                    (q, w @ to_part, w)
                    for q, w in zip(path[::every] + [path[-1]], waypoints[::every] + [waypoints[-1]], strict=True)
                ]
                clear = True
                for q, _, _ in states:
                    if collides(self.inserter.set_config(q, opening).manager, rest_mgr):
                        clear = False
                        break
                samples[km, j] = (states, clear)
            return samples[km, j]

        for kh in holder_order[:24]:
            gh = self.grasps[held][kh]
            if root and self.depth(held, kh) is None:
                continue
            ghb = gripper_body(self.T @ gh.pose, gh.finger_opening())
            if collides(ghb.manager, others_mgr):
                continue
            # the part's path against the holding gripper, then against the holding arm: the same sweeps come back at
            # other nodes (another subassembly, the same part, direction and length), so they are cached by their
            # exact inputs
            key = (part, held, kh, removal.tobytes(), length)
            if key not in self._gripper_sweeps:
                self._gripper_sweeps[key] = sweep_clear(part_body, ghb.manager, np.eye(4), removal, length, 0.002)[0]
                part_body.set_pose(np.eye(4))
            if not self._gripper_sweeps[key]:
                continue
            hold = self.hold_config(held, kh, self.manager([n for n in rest if n != held]))
            if hold is None:
                continue
            q_h, target_h = hold
            holder_mgr = self.holder.set_config(q_h, gh.finger_opening()).manager
            key = (part, q_h.tobytes(), gh.finger_opening(), removal.tobytes(), length)
            if key not in self._arm_sweeps:
                self._arm_sweeps[key] = sweep_clear(part_body, holder_mgr, np.eye(4), removal, length, 0.002)[0]
                part_body.set_pose(np.eye(4))
            if not self._arm_sweeps[key]:
                reason = "the moving part hits the holding arm on its path"
                continue
            for km in good_m:
                gm = self.grasps[part][km]
                for j, (path, waypoints, target_m) in enumerate(self.insert_path(part, km, direction, length)):
                    states, ok = sampled(km, j, path, waypoints, target_m, gm.finger_opening())
                    if ok:  # clear of the subassembly: now the holding arm, at every sampled state
                        for q, pose, w in states:
                            self.inserter.set_config(q, gm.finger_opening())
                            part_body.set_pose(pose)
                            gbm = grippers_m[km].set_pose(w)
                            if (
                                collides(self.inserter.manager, holder_mgr)
                                or collides(part_body.manager, holder_mgr)
                                or collides(gbm.manager, holder_mgr)
                            ):
                                ok = False
                                break
                    part_body.set_pose(np.eye(4))
                    self.holder.set_config(q_h, gh.finger_opening())
                    if not ok:
                        reason = "the inserting arm collides with the subassembly or the holding arm"
                    if ok and self.fixture(part, km) is None:
                        ok, reason = False, "no fixture holds the part stably for a reachable inserting grasp"
                    if ok and root and self.fixture(held, kh) is None:
                        ok, reason = False, "no fixture holds the first part stably for the holding grasp"
                    if ok:
                        ok = self.insert_clear(part, path, target_m, gm.finger_opening(), rest, rest_mgr, holder_mgr)
                        if not ok:
                            reason = "the inserting arm collides with the subassembly or the holding arm"
                    if ok:
                        return (km, path, target_m, kh, q_h, target_h), ""
        return None, reason

    # --- search ------------------------------------------------------------------------------------------------
    def holder_candidates(self, rest: frozenset, prev_held: str | None) -> list[str]:
        """The previous holder first (no regrasp), then the lowest parts (holding the bottom is usually stable)."""
        order = sorted(rest, key=lambda n: (round(float(self.world_verts[n][:, 2].min()), 4), -self.volume[n], n))
        if prev_held in rest:
            order.remove(prev_held)
            order.insert(0, prev_held)
        return order[:MAX_HOLDERS]

    def removal_order(self, state: frozenset) -> list[str]:
        """Top parts first (they go in last), then the smaller ones."""
        return sorted(state, key=lambda n: (-round(float(self.com[n][2]), 4), self.volume[n], n))

    def actions(self, state: frozenset) -> list[tuple[str, np.ndarray]]:
        """The (part, removal direction) pairs of a node in the order tried: gravity-friendly first (every insertion
        that is not upward, part by part in :meth:`removal_order`), then the upward insertions (a removal pointing
        down by more than :data:`UPWARD_Z`), which both arms can do but a person would avoid. With
        :attr:`allow_upward` False (the planner's first, gravity-friendly pass) upward insertions are not tried."""
        pairs = [(part, d) for part in self.removal_order(state) for d in self.directions(part, state - {part})]
        friendly = [p for p in pairs if p[1][2] >= -UPWARD_Z]
        return friendly if not self.allow_upward else friendly + [p for p in pairs if p[1][2] < -UPWARD_Z]

    def search(self, budget: int = 400, deadline: CpuDeadline | None = None) -> list[Step] | None:
        """Depth-first search; stops after ``budget`` evaluations (None if no plan was found within them).

        ``deadline`` (None: :data:`SEARCH_CPU_SECONDS` from now) is a safety net only: passing it raises
        :class:`SafetyLimitError`, naming the limit, the evaluations done and the deepest failure so far, instead of
        returning a result that would depend on the machine's speed."""
        t0 = time.time()
        self._deadline = CpuDeadline.after(SEARCH_CPU_SECONDS) if deadline is None else deadline
        self._budget = budget
        result = self._dfs(frozenset(self.names), None, 0)
        self.stats.seconds = time.time() - t0
        return None if result is None else list(reversed(result))

    def _check_time(self) -> None:
        if not self._deadline.passed():
            return
        f = self.stats.deepest_failure
        where = f" (deepest node {f['depth']}: {f['part']!r} failed the {f['check']} check: {f['detail']})" if f else ""
        raise SafetyLimitError(
            f"the sequence search ran past its {self._deadline.seconds:g} CPU s (a safety net; --time-limit) after "
            f"{self.stats.evaluations} of {self._budget} evaluations{where}; the evaluation budget decides the plan, "
            "so it stops rather than return another"
        )

    def _fail(self, depth: int, part: str, check: str, detail: str) -> None:
        """Remember the deepest node reached and the furthest check that failed there."""
        level = CHECK_ORDER.index(check)
        known = self.stats.deepest_failure
        if (
            depth > self.stats.deepest
            or not known
            or (depth == self.stats.deepest and level >= CHECK_ORDER.index(known["check"]))
        ):
            self.stats.deepest = depth
            self.stats.deepest_failure = {"depth": depth, "part": part, "check": check, "detail": detail}

    def _dfs(self, state: frozenset, prev: Step | None, depth: int) -> list[Step] | None:
        if len(state) == 1:
            return []
        for part, removal in self.actions(state):
            rest = state - {part}
            self._check_time()
            if self.stats.evaluations >= self._budget:
                self._fail(depth, part, "budget", f"{self.stats.evaluations} evaluations")
                return None
            self.stats.evaluations += 1
            ok, length = self.path_clear(part, rest, removal)
            if not ok:
                self._fail(depth, part, "path", f"blocked along {np.round(removal, 3).tolist()}")
                continue
            length += APPROACH_M
            for held in self.holder_candidates(rest, prev.held if prev else None):
                stable, info = self.stable(rest, held)
                if not stable:
                    self._fail(depth, part, "stability", f"held by {held}, {info.get('falls')} falls")
                    continue
                prefer = (prev.held, self.grasps[prev.held].index(prev.grasp_h)) if prev else None
                banned: set[int] = set()
                for _ in range(GRASP_RETRIES):
                    found, reason = self.dual_arm(part, -removal, length, rest, held, prefer, frozenset(banned))
                    if found is None:
                        self._fail(depth, part, "dual_arm", f"held by {held}: {reason}")
                        break
                    km, path, target_m, kh, q_h, target_h = found
                    banned.add(kh)
                    step = Step(
                        part,
                        -removal,
                        length,
                        rest,
                        held,
                        self.grasps[part][km],
                        target_m,
                        path,
                        self.grasps[held][kh],
                        target_h,
                        q_h,
                        info,
                    )
                    if prev is not None and (prev.held != held or prev.grasp_h is not step.grasp_h):
                        # between this step and the next (prev), the holding arm regrasps while the inserting
                        # arm keeps this part: the subassembly must stay put held by it
                        s_ok, s_info = self.stable(state, part)
                        if not s_ok:
                            self._fail(
                                depth,
                                part,
                                "stability",
                                f"regrasp while held by {part}: {s_info.get('falls')} falls",
                            )
                            continue
                        if not self.regrasp_clear(step, prev):
                            self._fail(
                                depth,
                                part,
                                "dual_arm",
                                f"regrasp onto {prev.held}: the holding arm's next grasp hits the inserting arm",
                            )
                            continue
                    rest_plan = self._dfs(rest, step, depth + 1)
                    if rest_plan is not None:
                        return [step, *rest_plan]
                    if self.stats.evaluations >= self._budget:
                        return None
                if banned:
                    break  # this removal had feasible grasp pairs here; other holders rarely fix the subtree
        return None
