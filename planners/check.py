"""``mani-assembly plan check``: re-verify a plan from its files alone.

Checks, in order, and stops at the first failure with the step named: the parts (meshes and collision pieces agree),
the sequence (every part placed once, each step's subassembly is what came before), each step's stability (SAPIEN:
the held subassembly stays put and settles at most 2 mm across the insertion direction where the step's part meets
it), its straight-line insertion path (FCL sweep), IK consistency (FK of the planned joints reaches the planned TCP
poses), every joint-space path (collision-free against table, fixtures, parts and the other arm, within limits), and
every fixture (drop test and straight lift).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from mani_assembly.geometry import check_pieces, load_pieces, pieces_use_pcm
from mani_assembly.geometry.collide import (
    Body,
    collides,
    distance,
    fcl_convex,
    group_manager,
    mesh_body,
    pieces_body,
    sweep_clear,
)
from mani_assembly.geometry.mesh_bvh import penetration_tolerance
from mani_assembly.plans import (
    Plan,
    PlanObstacles,
    PlanSegment,
    load_plan,
    pose_to_matrix,
    resolve_plan_path,
    rotation_angle,
)
from planners.fixtures import Fixture, verify_fixture
from planners.motion import path_states, required_clearance
from planners.problem import PATH_STEP_M
from planners.robot import PandaArm
from planners.stability import MAX_MATE_DRIFT_M, mate_drift, simulate_held
from planners.state_check import mover_pairs
from planners.workcell import load_workcell

POSE_TOL_M = 1e-4
RRT_TRANSITS = ("to_pick", "transfer")
"""Segments that are one RRT-connect transit from their first to their last configuration, which keep the plan's
``transit_clearance_m`` where it states one (:func:`planners.motion.required_clearance`); a regrasp's segment starts
with a straight retreat."""
CLEARANCE_SLACK_M = 1e-3  # physics pieces here, planning pieces there: a user plan's differ by up to its clearance
ROT_TOL_RAD = 1e-3
PIECE_VOLUME_TOLERANCE = 0.05
"""Collision pieces must fill their mesh's volume within this fraction (exact pieces: 1e-12; gated CoACD: 0.05)."""
CLEARANCE_VOLUME_TOLERANCE = 0.05
"""With ``clearance_m``: against ``V - clearance / 2 x A`` to ``V`` (the mesh's volume and area): pieces whose faces on
the part's surface all moved in by half the clearance (:func:`planners.parts.shrink_pieces`; CoACD decomposes the
mesh offset inward by as much) fill the first, exact pieces pulled back only where the part meets another
(:func:`mani_assembly.geometry.clearance.contact_clearance`) fill something in between."""


class PlanCheckError(RuntimeError):
    """A plan failed verification; the message names the step (or part, or fixture) and the reason."""


@dataclass
class CheckReport:
    plan: str
    checks: dict[str, int] = field(default_factory=dict)

    def add(self, name: str, n: int = 1) -> None:
        self.checks[name] = self.checks.get(name, 0) + n


def _pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    rel = np.linalg.inv(a) @ b
    return float(np.linalg.norm(rel[:3, 3])), rotation_angle(rel)


@dataclass
class ExactParts:
    """The plan's part meshes as exact BVH bodies (metres), at the assembled pose (``world``) and in the CAD frame
    (``cad``): what the planner checked part-against-part collisions with."""

    world: dict[str, Body]
    cad: dict[str, Body]
    tolerance: float

    def sweep(self, moving: str, fixed: list[str], removal: np.ndarray, length: float) -> tuple[bool, float]:
        ok, at, _ = sweep_clear(
            self.world[moving], group_manager([self.world[n] for n in fixed]), np.eye(4), removal, length, PATH_STEP_M
        )
        self.world[moving].set_pose(np.eye(4))
        return ok, at


def planning_bodies(plan: Plan, parts: dict, T: np.ndarray) -> ExactParts:
    world, cad = {}, {}
    for name, p in parts.items():
        mesh = trimesh.load(p.mesh, force="mesh", process=False)
        mesh.apply_scale(p.mesh_scale)
        mesh.merge_vertices()
        tol = penetration_tolerance(mesh.vertices)
        world[name] = mesh_body(mesh.vertices, mesh.faces, T, tol)
        cad[name] = mesh_body(mesh.vertices, mesh.faces, None, tol)
    return ExactParts(world, cad, max(b.tolerance for b in world.values()))


def plan_file(name_or_path: str | Path) -> Path:
    return resolve_plan_path(name_or_path)


def _check_parts(plan: Plan, report: CheckReport) -> tuple[dict[str, list[np.ndarray]], bool]:
    """Each part's collision pieces against its mesh (volume, within the clearance where the plan keeps one) and its
    assembled pose against the assembly frame; returns the pieces per part (CAD frame), and whether their physics
    runs with PCM (the pieces file's own setting, as the env and the planner's stability check take it)."""
    if plan.collision is None:
        raise PlanCheckError(f"{plan.path}: no collision pieces file ('collision')")
    groups, meta = load_pieces(plan.collision)
    cad_pieces = {}
    for p in plan.parts:
        mesh = trimesh.load(p.mesh, force="mesh", process=False)
        mesh.apply_scale(p.mesh_scale)  # the mesh file's units -> metres
        if p.name not in groups:
            raise PlanCheckError(f"part {p.name!r}: no collision pieces in {plan.collision}")
        try:
            if plan.clearance_m:  # pieces pulled back by half the clearance where (or wherever) the part meets others
                lowest = float(mesh.volume) - 0.5 * plan.clearance_m * float(mesh.area)
                check_pieces(
                    p.name,
                    groups[p.name],
                    float(mesh.volume),
                    volume_tolerance=CLEARANCE_VOLUME_TOLERANCE,
                    lowest_volume=lowest,
                )
            else:
                check_pieces(p.name, groups[p.name], float(mesh.volume), volume_tolerance=PIECE_VOLUME_TOLERANCE)
        except ValueError as exc:
            raise PlanCheckError(f"part {p.name!r}: collision pieces do not match its mesh: {exc}") from exc
        if _pose_error(pose_to_matrix(p.assembled_pose), plan.assembly_frame)[0] > POSE_TOL_M:
            raise PlanCheckError(f"part {p.name!r}: assembled_pose differs from assembly_frame")
        cad_pieces[p.name] = groups[p.name]
        report.add("parts")
    return cad_pieces, pieces_use_pcm(meta)


@dataclass
class _FixtureScene:
    """Where the fixtures stand (world), their collision bodies, and each part's pose in its fixture (world)."""

    poses: dict[str, np.ndarray]
    bodies: dict[str, Body]
    picks: dict[str, np.ndarray]


def _check_fixtures(
    plan: Plan, cad_pieces: dict[str, list[np.ndarray]], verify: bool, report: CheckReport
) -> _FixtureScene:
    """The fixtures' files, one per part, and (``verify``) each one's drop test and straight lift."""
    scene = _FixtureScene({}, {}, {})
    fgroups, _ = load_pieces(plan.fixture_collision)
    for f in plan.fixtures:
        name = f.part
        if not f.stl.is_file():
            raise PlanCheckError(f"fixture {name!r}: {f.stl} missing")
        scene.poses[name] = pose_to_matrix(f.pose)
        scene.picks[name] = pose_to_matrix(f.part_pose)
        scene.bodies[name] = Body([fcl_convex(p) for p in fgroups[name]]).set_pose(scene.poses[name])
        if verify:
            in_fixture = np.linalg.inv(scene.poses[name]) @ scene.picks[name]
            fx = Fixture(name, in_fixture, f.pocket_depth_m, np.asarray(f.size_m), None, fgroups[name])
            try:
                verify_fixture(fx, cad_pieces[name])
            except ValueError as exc:
                raise PlanCheckError(f"fixture {name!r}: {exc}") from exc
            report.add("fixtures (drop + lift)")
    if sorted(scene.poses) != sorted(cad_pieces):
        raise PlanCheckError(f"fixtures {sorted(scene.poses)} do not cover the parts {sorted(cad_pieces)}")
    return scene


class _SegmentCheck:
    """Every configuration of a joint path (:func:`planners.motion.path_states`) within the joint limits and
    collision-free against the scene its segment names (table, fixtures, the assembled parts, the parts still in their
    fixtures, the other arm), what the arm carries included; and a transit's clearance from what the other arm holds,
    where the plan states one."""

    def __init__(self, plan: Plan, workcell, exact: ExactParts, cad_pieces, fixtures: _FixtureScene):
        self.plan, self.arms, self.exact = plan, workcell.arms, exact
        self.table = workcell.table_body()
        self.fixture_manager = group_manager(list(fixtures.bodies.values()))
        self.waiting = {n: pieces_body(cad_pieces[n]).set_pose(fixtures.picks[n]) for n in cad_pieces}
        self.pieces = {n: pieces_body(cad_pieces[n]) for n in cad_pieces}  # the clearance is to the physics pieces

    def _managers(self, obst: PlanObstacles) -> list:
        managers = [group_manager([self.table]), self.fixture_manager]
        if obst.assembled:
            managers.append(group_manager([self.exact.world[n].set_pose(np.eye(4)) for n in obst.assembled]))
        if obst.in_fixtures:
            managers.append(group_manager([self.waiting[n] for n in obst.in_fixtures]))
        return managers

    def __call__(self, where: str, seg: PlanSegment, grasp: np.ndarray | None) -> None:
        arm, other = self.arms[seg.arm], self.arms["holder" if seg.arm == "inserter" else "inserter"]
        obst = seg.obstacles
        if obst is None:
            raise PlanCheckError(f"{where}: {seg.arm} {seg.kind} segment has no 'obstacles' (the scene to check)")
        managers = self._managers(obst)
        other.set_config(obst.other_arm_q, obst.other_arm_finger_opening_m)
        carried = self.exact.cad[seg.carrying] if seg.carrying else None
        g_inv = np.linalg.inv(grasp) if carried is not None else None
        gap = None  # the transit clearance: only RRT transits, only where the plan states one
        if self.plan.transit_clearance_m and seg.kind in RRT_TRANSITS:
            gap = self._transit_gap(seg, arm, other, g_inv)
            ends = (np.asarray(seg.q[0], dtype=np.float64), np.asarray(seg.q[-1], dtype=np.float64))
            at_ends = (gap(ends[0]), gap(ends[1]))
        for q in path_states(list(seg.q)):
            if not arm.within_limits(q):
                raise PlanCheckError(f"{where}: {seg.kind} leaves the joint limits at {np.round(q, 3).tolist()}")
            arm.set_config(q, seg.finger_opening_m)
            hits = [collides(arm.manager, m) for m in managers] + [collides(arm.manager, other.manager)]
            if carried is not None:
                carried.set_pose(arm.fk(q) @ g_inv)
                hits += [collides(carried.manager, m) for m in managers] + [collides(carried.manager, other.manager)]
            if any(hits):
                raise PlanCheckError(f"{where}: {seg.arm} {seg.kind} path collides at {np.round(q, 3).tolist()}")
            if gap is not None:
                need = required_clearance(q, ends[0], ends[1], *at_ends, clearance=self.plan.transit_clearance_m)
                kept = gap(q)
                if kept < need - CLEARANCE_SLACK_M:
                    raise PlanCheckError(
                        f"{where}: {seg.arm} {seg.kind} passes {kept * 1e3:.1f} mm from the other arm, the assembled "
                        f"parts or a waiting part at {np.round(q, 3).tolist()} (a transit keeps {need * 1e3:.1f} mm "
                        "there)"
                    )

    def _transit_gap(self, seg: PlanSegment, arm: PandaArm, other: PandaArm, g_inv):
        """The distance from the arm at ``q`` (and what it carries) to the other arm, the assembled parts and the parts
        waiting in their fixtures."""
        T = self.plan.assembly_frame
        held = [other.manager]
        kept = [self.pieces[n].set_pose(T) for n in seg.obstacles.assembled]
        kept += [self.waiting[n] for n in seg.obstacles.in_fixtures]
        if kept:
            held.append(group_manager(kept))
        carried = self.pieces[seg.carrying] if seg.carrying else None

        def gap(q: np.ndarray) -> float:
            return min(distance(a, b) for a, b in mover_pairs(arm, q, seg.finger_opening_m, carried, g_inv, held))

        return gap


def _check_step(
    where: str,
    step,
    plan: Plan,
    arms: dict[str, PandaArm],
    exact: ExactParts,
    world_pieces: dict[str, list[np.ndarray]],
    stability: bool,
    pcm: bool,
    report: CheckReport,
) -> None:
    """One step: the held sub-assembly's stability, the straight insertion path (from ``insertion_length_m`` back
    to the assembled pose, clear of the sub-assembly), and IK consistency (the planned joints' FK on the path and on
    the holding grasp)."""
    T = plan.assembly_frame
    assembled = list(step.assembled)
    if stability and len(assembled) > 1:
        res = simulate_held({n: world_pieces[n] for n in sorted(assembled)}, step.held, pcm=pcm)
        if not res.stable:
            raise PlanCheckError(f"{where}: the subassembly held by {step.held!r} is not stable ({res.worst} moves)")
        drift, mate = mate_drift(world_pieces, world_pieces[step.moving], step.insertion_direction, res.settled)
        if drift > MAX_MATE_DRIFT_M:
            raise PlanCheckError(
                f"{where}: the subassembly held by {step.held!r} settles {drift * 1e3:.1f} mm across the insertion "
                f"direction where {step.moving!r} meets {mate!r} (at most {MAX_MATE_DRIFT_M * 1e3:.1f} mm)"
            )
        report.add("stability")
    path = [pose_to_matrix(p) for p in step.insertion_path]
    d = step.insertion_direction
    start_off = path[0][:3, 3] - T[:3, 3]
    length = float(np.linalg.norm(start_off))
    if abs(length - step.insertion_length_m) > 1e-6 or np.linalg.norm(start_off / max(length, 1e-12) + d) > 1e-6:
        raise PlanCheckError(
            f"{where}: insertion path does not start {step.insertion_length_m} m back along the insertion direction"
        )
    if _pose_error(path[-1], T)[0] > 1e-7:
        raise PlanCheckError(f"{where}: insertion path does not end at the assembled pose")
    ok, at = exact.sweep(step.moving, assembled, -d, length)
    if not ok:
        raise PlanCheckError(
            f"{where}: insertion path penetrates the subassembly {at:.4f} m from home "
            f"(deeper than {exact.tolerance * 1e3:.3f} mm)"
        )
    report.add("insertion paths")
    insert = [s for s in step.segments if s.kind == "insert"][0]
    for q, pose in zip(insert.q, path, strict=True):
        e_p, e_r = _pose_error(arms["inserter"].fk(np.asarray(q)), pose @ step.grasp_moving)
        if e_p > POSE_TOL_M or e_r > ROT_TOL_RAD:
            raise PlanCheckError(f"{where}: inserter FK is {e_p * 1e3:.3f} mm / {e_r:.4f} rad off the path")
    e_p, e_r = _pose_error(arms["holder"].fk(step.q_hold), T @ step.grasp_held)
    if e_p > POSE_TOL_M or e_r > ROT_TOL_RAD:
        raise PlanCheckError(f"{where}: holder FK is {e_p * 1e3:.3f} mm / {e_r:.4f} rad off its grasp")
    report.add("IK consistency", len(path) + 1)


def check_plan(name_or_path: str | Path, stability: bool = True, fixtures: bool = True) -> CheckReport:
    """Verify a plan; raises :class:`PlanCheckError` naming what failed. Returns the counts of checks passed.

    The plan is read through :func:`mani_assembly.plans.load_plan`: a malformed file fails there, with the
    file and the field named (a ``ValueError``)."""
    plan = load_plan(name_or_path)
    report = CheckReport(str(plan.path))
    workcell = load_workcell(plan.workcell)
    arms: dict[str, PandaArm] = workcell.arms
    T = plan.assembly_frame
    cad_pieces, pcm = _check_parts(plan, report)
    world_pieces = {n: [q @ T[:3, :3].T + T[:3, 3] for q in v] for n, v in cad_pieces.items()}
    # part against part (insertion paths, carried parts, assembled parts as obstacles): the exact meshes, as planned
    exact = planning_bodies(plan, {p.name: p for p in plan.parts}, T)
    report.add("sequence")  # load_plan checked it: every part placed once, each step's subassembly what came before
    scene = _check_fixtures(plan, cad_pieces, fixtures, report)
    check_segment = _SegmentCheck(plan, workcell, exact, cad_pieces, scene)
    for seg in plan.setup:
        check_segment(f"setup ({plan.first_part})", seg, plan.first_grasp)
        report.add("joint paths")
    for k, step in enumerate(plan.steps):
        where = f"step {k} ({step.moving})"
        _check_step(where, step, plan, arms, exact, world_pieces, stability, pcm, report)
        for seg in step.segments:
            check_segment(where, seg, step.grasp_moving if seg.arm == "inserter" else step.grasp_held)
            report.add("joint paths")
    return report
