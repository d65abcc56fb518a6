"""The search problem of assembly by disassembly (:mod:`planners.sequence` searches it): the parts posed at the
assembly area in one orientation, their exact-mesh bodies, grasp sets and fixtures, the candidate removal directions,
and the two checks that need no arm. The **path check**: an FCL sweep of the part's exact mesh against the others'
exact meshes, conservative advancement with blind steps of :data:`PATH_STEP_M`; touching and sliding allowed,
penetration deeper than the two parts' size-scaled tolerances is not (:mod:`mani_assembly.geometry.mesh_bvh`). The
**stability check**: the remaining parts, held by the holding arm's grasp on one of them, stay put in SAPIEN, and
settle at most :data:`planners.stability.MAX_MATE_DRIFT_M` across the insertion direction where the removed part
meets them (:meth:`AssemblyProblem.mate_drift`). The dual-arm check is :mod:`planners.dual_arm`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import fcl
import numpy as np

from mani_assembly.geometry.collide import group_manager, mesh_body, removal_length, shrunk_hulls, sweep_clear
from planners.fixtures import DropTestError, Fixture, FixtureError, build_fixture, fixture_depth
from planners.grasps import Grasp, collision_free_grasps
from planners.parts import PartGeom
from planners.robot import PandaArm
from planners.stability import mate_drift, simulate_held, use_pcm
from planners.workcell import Workcell

PATH_STEP_M = 0.0002
"""Largest blind step of the path check: below half the 0.5 mm joint clearance."""
N_GRASPS = 64
N_SPREAD = 32
"""Grasps per part added, beyond the first N_GRASPS, spread over the whole part (:func:`collision_free_grasps`),
when the search with N_GRASPS fails in every orientation."""


@dataclass
class SearchStats:
    """What a search in one orientation cost, counted where it is spent (the checks here, the dual-arm check, the
    tree search); the planner's summary records them."""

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


def _assembly_frame(assembly_pose: np.ndarray, orientation: np.ndarray, parts: list[PartGeom]) -> np.ndarray:
    """The world pose (4x4) of the CAD frame: ``assembly_pose`` turned by ``orientation`` (3x3, applied to the CAD
    frame) about the centre of the parts' bounding box."""
    frame = assembly_pose.copy()
    frame[:3, :3] = assembly_pose[:3, :3] @ orientation
    # keep the assembly's lowest point where it would be unrotated, so the table stays out of the way
    cad_v = np.concatenate([p.vertices for p in parts])
    centre = 0.5 * (cad_v.min(axis=0) + cad_v.max(axis=0))
    frame[:3, 3] = assembly_pose[:3, 3] - frame[:3, :3] @ centre
    return frame


def _share_bodies(shared: dict, parts: dict[str, PartGeom]) -> None:
    """Into ``shared``, once: each part's shrunk convex hulls, its tolerance and its exact-mesh body in the CAD
    frame (none of them depends on the orientation)."""
    if "hulls" in shared:
        return
    shared["hulls"] = {n: shrunk_hulls(p.pieces) for n, p in parts.items()}
    shared["tolerance"] = {n: p.tolerance() for n, p in parts.items()}
    shared["cad_bodies"] = {n: mesh_body(*p.welded(), tolerance=shared["tolerance"][n]) for n, p in parts.items()}


def _share_grasps(shared: dict, parts: dict[str, PartGeom], seed: int, n_spread: int) -> None:
    """Into ``shared``, unless it holds them for ``n_spread`` already: each part's :data:`N_GRASPS` collision-free
    grasps and ``n_spread`` more (:func:`collision_free_grasps`, part k's drawn from the stream ``seed + k``), the
    spread ones scored by the depth of the fixture pocket that exposes them."""
    if shared.get("grasps_spread") == n_spread:
        return
    shared["grasps_spread"] = n_spread
    shared["grasps"] = {
        n: collision_free_grasps(
            p.mesh,
            shared["cad_bodies"][n],
            np.random.default_rng(seed + k),
            N_GRASPS,
            n_spread=n_spread,
            prefer=lambda g, mesh=p.mesh: fixture_depth(mesh, g),
        )
        for k, (n, p) in enumerate(parts.items())
    }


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
        stepped_fixtures: bool = False,
    ):
        """``shared``: a dict kept across the orientations tried for one assembly; what does not depend on the
        orientation (shrunk collision hulls, grasp sets, CAD-frame bodies, fixtures) is computed once into it.
        ``n_spread``: grasps per part kept beyond the first :data:`N_GRASPS`, spread over the whole part.
        ``stepped_fixtures``: where a part fails the drop test in its flat-floored pocket, try a stepped floor
        (:func:`planners.fixtures.build_fixture`)."""
        shared = {} if shared is None else shared
        self.parts = {p.name: p for p in parts}
        self.names = [p.name for p in parts]
        self.workcell = workcell
        self.orientation = np.asarray(orientation, dtype=np.float64)  # 3x3 rotation applied to the CAD frame
        self.T = _assembly_frame(workcell.assembly_pose, self.orientation, parts)
        self.world_pieces = {n: [p @ self.T[:3, :3].T + self.T[:3, 3] for p in g.pieces] for n, g in self.parts.items()}
        self.world_verts = {n: np.concatenate(v) for n, v in self.world_pieces.items()}
        _share_bodies(shared, self.parts)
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
        _share_grasps(shared, self.parts, seed, n_spread)
        self.grasps = shared["grasps"]
        self.table = workcell.table_body()
        self.inserter: PandaArm = workcell.arms["inserter"]
        self.holder: PandaArm = workcell.arms["holder"]
        self.stats = SearchStats()
        self._path_cache: dict = {}
        self._stab_cache: dict = {}
        self._settled: dict = {}  # (parts, held) -> each free part's settling motion
        self._fixtures: dict = shared.setdefault("fixtures", {})  # CAD frame: the same in every orientation
        self._fixture_depth: dict = shared.setdefault("fixture_depth", {})
        self._outlines: dict = shared.setdefault("fixture_outlines", {})  # per part: pocket outlines by orientation
        self.stepped_fixtures = stepped_fixtures

    def fixture(self, part: str, k: int) -> Fixture | None:
        """The verified fixture for grasp ``k`` on ``part`` (cached), or None if none holds it stably: the
        flat-floored one, else (``stepped_fixtures``, where the part failed the flat one's drop test) the stepped
        one."""
        flat = self._built(part, k, stepped=False)
        if self.stepped_fixtures and isinstance(flat, DropTestError):
            stepped = self._built(part, k, stepped=True)
            return stepped if isinstance(stepped, Fixture) else None
        return flat if isinstance(flat, Fixture) else None

    def _built(self, part: str, k: int, stepped: bool) -> Fixture | FixtureError:
        """The fixture for grasp ``k`` on ``part`` with a flat or a stepped floor (cached), or the error that refused
        it (a drop test's decides whether the stepped one is tried)."""
        key = (part, k, "stepped") if stepped else (part, k)
        if key not in self._fixtures:
            try:
                self._fixtures[key] = build_fixture(
                    part,
                    self.parts[part].mesh,
                    self.parts[part].pieces,
                    self.grasps[part][k],
                    hulls=self.hulls[part],
                    outlines=self._outlines.setdefault(part, {}),
                    stepped=stepped,
                )
            except FixtureError as exc:
                self._fixtures[key] = exc.with_traceback(None)  # the error alone: its frames hold the meshes
        return self._fixtures[key]

    def depth(self, part: str, k: int) -> float | None:
        """Fixture pocket depth for grasp ``k`` on ``part`` (cached; None: no fixture can expose this grasp)."""
        key = (part, k)
        if key not in self._fixture_depth:
            self._fixture_depth[key] = fixture_depth(self.parts[part].mesh, self.grasps[part][k])
        return self._fixture_depth[key]

    def manager(self, names) -> fcl.DynamicAABBTreeCollisionManager:
        """One broad-phase manager of the parts ``names`` as assembled, and the table."""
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
        """The path check (cached): can ``part`` leave ``rest`` along ``direction``, and how far it travels until it
        is wholly clear of them (m, 1 mm beyond)."""
        key = (part, rest, tuple(np.round(direction, 6)))
        if key not in self._path_cache:
            length = removal_length(self.world_verts[part], [q for n in rest for q in self.world_pieces[n]], direction)
            length += 0.001
            ok = self._path_known(*key)
            if ok is None:
                self.stats.path_checks += 1
                fixed = self.manager(rest)
                ok, _, queries = sweep_clear(self.bodies[part], fixed, np.eye(4), direction, length, PATH_STEP_M)
                self.bodies[part].set_pose(np.eye(4))
                self.stats.path_queries += queries
            self._path_cache[key] = (ok, length)
        return self._path_cache[key]

    def _path_known(self, part: str, rest: frozenset, direction: tuple) -> bool | None:
        """The path check's answer where an earlier check implies it, else None: a part clear of more parts along a
        direction is clear of fewer (the search removes parts, so most of its clear paths were checked against a
        superset first), and a part blocked by fewer is blocked by more. The stool: 12 of 105 sweeps, 2 of their 4.7
        CPU s; the same plans."""
        for (p, r, d), (ok, _) in self._path_cache.items():
            if p == part and d == direction and ((ok and r >= rest) or (not ok and r <= rest)):
                return ok
        return None

    def stable(self, parts: frozenset, held: str) -> tuple[bool, dict]:
        """The stability check (cached): do ``parts`` stay put with ``held`` held, and how far they settle."""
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
                self._settled[key] = res.settled
        return self._stab_cache[key]

    def mate_drift(self, part: str, parts: frozenset, held: str, direction) -> tuple[float, str | None]:
        """How far ``parts`` held by ``held`` settle (:meth:`stable`, run first) across ``direction`` where ``part``
        meets them at its assembled pose (:func:`planners.stability.mate_drift`)."""
        settled = self._settled.get((parts, held))
        if not settled:
            return 0.0, None
        return mate_drift(self.world_pieces, self.world_pieces[part], direction, settled)
