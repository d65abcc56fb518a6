"""``mani-assembly plan check``: re-verify a plan from its files alone.

Checks, in order, and stops at the first failure with the step named: the parts (meshes and collision pieces agree),
the sequence (every part placed once, each step's subassembly is what came before), each step's stability (SAPIEN),
its straight-line insertion path (FCL sweep), IK consistency (FK of the planned joints reaches the planned TCP
poses), every joint-space path (collision-free against table, fixtures, parts and the other arm, within limits),
and every fixture (drop test and straight lift).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from mani_assembly.geometry import check_pieces, load_pieces
from planners.collide import Body, collides, fcl_convex, group_manager, pieces_body, sweep_clear
from planners.fixtures import Fixture, verify_fixture
from planners.motion import path_states
from planners.robot import PandaArm
from planners.stability import simulate_held
from planners.workcell import load_workcell, pose_to_matrix

POSE_TOL_M = 1e-4
ROT_TOL_RAD = 1e-3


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
    angle = float(np.arccos(np.clip((np.trace(rel[:3, :3]) - 1) / 2, -1, 1)))
    return float(np.linalg.norm(rel[:3, 3])), angle


def plan_file(name_or_path: str | Path) -> Path:
    from mani_assembly.tasks import resolve_plan_path

    return resolve_plan_path(name_or_path)


def check_plan(name_or_path: str | Path, stability: bool = True, fixtures: bool = True) -> CheckReport:
    """Verify a plan; raises :class:`PlanCheckError` naming what failed. Returns the counts of checks passed."""
    path = plan_file(name_or_path)
    root = path.parent
    plan = json.loads(path.read_text())
    report = CheckReport(str(path))
    if plan.get("schema_version") != 1 or plan.get("units") != "m":
        raise PlanCheckError(f"{path}: expected schema_version 1 in metres")
    wc = load_workcell(root / plan["workcell"])
    arms: dict[str, PandaArm] = wc.arms
    T = np.asarray(plan["assembly_frame"])
    groups, _ = load_pieces(root / plan["collision"])
    parts = {p["name"]: p for p in plan["parts"]}
    cad_pieces = {}
    for name, p in parts.items():
        mesh = trimesh.load(root / p["mesh"], force="mesh", process=False)
        mesh.apply_scale(float(p.get("mesh_scale", 1.0)))  # the mesh file's units -> metres
        if name not in groups:
            raise PlanCheckError(f"part {name!r}: no collision pieces in {plan['collision']}")
        try:
            check_pieces(name, groups[name], float(mesh.volume))
        except ValueError as exc:
            raise PlanCheckError(f"part {name!r}: collision pieces do not match its mesh: {exc}") from exc
        if _pose_error(pose_to_matrix(p["assembled_pose"]), T)[0] > POSE_TOL_M:
            raise PlanCheckError(f"part {name!r}: assembled_pose differs from assembly_frame")
        cad_pieces[name] = groups[name]
        report.add("parts")
    world_pieces = {n: [q @ T[:3, :3].T + T[:3, 3] for q in v] for n, v in cad_pieces.items()}
    bodies = {n: pieces_body(v) for n, v in world_pieces.items()}
    cad_bodies = {n: pieces_body(v) for n, v in cad_pieces.items()}
    table = wc.table_body()
    first = plan["first_part"]["part"]
    seen = [first]
    for k, step in enumerate(plan["steps"]):
        if sorted(step["assembled"]) != sorted(seen):
            raise PlanCheckError(f"step {k} ({step['moving']}): assembled parts {step['assembled']} != {sorted(seen)}")
        seen.append(step["moving"])
    if sorted(seen) != sorted(parts):
        raise PlanCheckError(f"sequence {seen} does not place every part exactly once ({sorted(parts)})")
    report.add("sequence")

    # fixtures
    fixture_poses, fixture_bodies, pick_poses = {}, {}, {}
    fgroups, _ = load_pieces(root / "fixtures" / "collision.json")
    for f in plan["fixtures"]:
        name = f["part"]
        if not (root / f["stl"]).is_file():
            raise PlanCheckError(f"fixture {name!r}: {f['stl']} missing")
        fixture_poses[name] = pose_to_matrix(f["pose"])
        pick_poses[name] = pose_to_matrix(f["part_pose"])
        fixture_bodies[name] = Body([fcl_convex(p) for p in fgroups[name]]).set_pose(fixture_poses[name])
        if fixtures:
            in_fixture = np.linalg.inv(fixture_poses[name]) @ pick_poses[name]
            fx = Fixture(name, in_fixture, f["pocket_depth_m"], np.asarray(f["size_m"]), None, fgroups[name])
            try:
                verify_fixture(fx, cad_pieces[name])
            except ValueError as exc:
                raise PlanCheckError(f"fixture {name!r}: {exc}") from exc
            report.add("fixtures (drop + lift)")
    if sorted(fixture_poses) != sorted(parts):
        raise PlanCheckError(f"fixtures {sorted(fixture_poses)} do not cover the parts {sorted(parts)}")
    waiting_bodies = {n: pieces_body(cad_pieces[n]).set_pose(pick_poses[n]) for n in parts}

    def env(obst: dict) -> list:
        managers = [group_manager([table]), group_manager(list(fixture_bodies.values()))]
        if obst["assembled"]:
            managers.append(group_manager([bodies[n].set_pose(np.eye(4)) for n in obst["assembled"]]))
        if obst["in_fixtures"]:
            managers.append(group_manager([waiting_bodies[n] for n in obst["in_fixtures"]]))
        return managers

    def check_segment(where: str, seg: dict, grasp: np.ndarray | None) -> None:
        arm, other = arms[seg["arm"]], arms["holder" if seg["arm"] == "inserter" else "inserter"]
        obst = seg["obstacles"]
        managers = env(obst)
        other.set_config(np.asarray(obst["other_arm_q"]), obst["other_arm_finger_opening_m"])
        carried = cad_bodies[seg["carrying"]] if seg["carrying"] else None
        g_inv = np.linalg.inv(grasp) if carried is not None else None
        for q in path_states(seg["q"]):
            if not arm.within_limits(q):
                raise PlanCheckError(f"{where}: {seg['kind']} leaves the joint limits at {np.round(q, 3).tolist()}")
            arm.set_config(q, seg["finger_opening_m"])
            hits = [collides(arm.manager, m) for m in managers] + [collides(arm.manager, other.manager)]
            if carried is not None:
                carried.set_pose(arm.fk(q) @ g_inv)
                hits += [collides(carried.manager, m) for m in managers] + [collides(carried.manager, other.manager)]
            if any(hits):
                raise PlanCheckError(f"{where}: {seg['arm']} {seg['kind']} path collides at {np.round(q, 3).tolist()}")
        report.add("joint paths")

    root_grasp = np.asarray(plan["first_part"]["grasp"]["tcp_in_part"])
    for seg in plan["setup"]:
        check_segment(f"setup ({first})", seg, root_grasp)
    for k, step in enumerate(plan["steps"]):
        where = f"step {k} ({step['moving']})"
        moving, held = step["moving"], step["held"]
        assembled = list(step["assembled"])
        if stability and len(assembled) > 1:
            res = simulate_held({n: world_pieces[n] for n in sorted(assembled)}, held)
            if not res.stable:
                raise PlanCheckError(f"{where}: the subassembly held by {held!r} is not stable ({res.worst} moves)")
            report.add("stability")
        # the straight-line insertion path
        path = [pose_to_matrix(p) for p in step["insertion_path"]]
        d = np.asarray(step["insertion_direction"])
        start_off = path[0][:3, 3] - T[:3, 3]
        length = float(np.linalg.norm(start_off))
        if abs(length - step["insertion_length_m"]) > 1e-6 or np.linalg.norm(start_off / max(length, 1e-12) + d) > 1e-6:
            raise PlanCheckError(
                f"{where}: insertion path does not start {step['insertion_length_m']} m back along "
                f"the insertion direction"
            )
        if _pose_error(path[-1], T)[0] > 1e-7:
            raise PlanCheckError(f"{where}: insertion path does not end at the assembled pose")
        ok, at, _ = sweep_clear(
            bodies[moving], group_manager([bodies[n] for n in assembled]), np.eye(4), -d, length, 0.0002
        )
        bodies[moving].set_pose(np.eye(4))
        if not ok:
            raise PlanCheckError(f"{where}: insertion path collides with the subassembly {at:.4f} m from home")
        report.add("insertion paths")
        # IK consistency
        g_m = np.asarray(step["grasp_moving"]["tcp_in_part"])
        g_h = np.asarray(step["grasp_held"]["tcp_in_part"])
        insert = [s for s in step["segments"] if s["kind"] == "insert"][0]
        if len(insert["q"]) != len(path):
            raise PlanCheckError(f"{where}: insert joint path has {len(insert['q'])} configurations, path {len(path)}")
        for q, pose in zip(insert["q"], path, strict=True):
            e_p, e_r = _pose_error(arms["inserter"].fk(np.asarray(q)), pose @ g_m)
            if e_p > POSE_TOL_M or e_r > ROT_TOL_RAD:
                raise PlanCheckError(f"{where}: inserter FK is {e_p * 1e3:.3f} mm / {e_r:.4f} rad off the path")
        e_p, e_r = _pose_error(arms["holder"].fk(np.asarray(step["grasp_held"]["q"])), T @ g_h)
        if e_p > POSE_TOL_M or e_r > ROT_TOL_RAD:
            raise PlanCheckError(f"{where}: holder FK is {e_p * 1e3:.3f} mm / {e_r:.4f} rad off its grasp")
        report.add("IK consistency", len(path) + 1)
        for seg in step["segments"]:
            check_segment(where, seg, g_m if seg["arm"] == "inserter" else g_h)
    return report
