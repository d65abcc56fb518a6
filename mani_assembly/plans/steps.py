"""A plan as the simulator needs it: which collision file a geometry preset means, where the fixtures' pieces are,
and one step's scene (the moving part's pieces in its joint frame, the assembled parts' pieces, the goal, the engaged
length).

It reads the plan, the CAD presets and the collision pieces, and uses FCL, so ``import mani_assembly.plans`` does not
load it: import ``mani_assembly.plans.steps``. Numpy in and out; no torch, SAPIEN or ManiSkill.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from mani_assembly.cad.assemblies import ASSEMBLY_PRESETS, lead_in_collision_name
from mani_assembly.cad.fmb import PRESETS
from mani_assembly.geometry import load_pieces, transform_points
from mani_assembly.geometry.collide import farther_than
from mani_assembly.geometry.engagement import PLACEMENT_M
from mani_assembly.geometry.joints import convex_manager, engaged_length, leading_feature_frame
from mani_assembly.plans.model import Plan
from mani_assembly.plans.poses import pose_to_matrix
from mani_assembly.plans.read import load_plan, resolve_plan_path, shipped_plans


@dataclass(frozen=True)
class StepScene:
    """Everything one step needs, in the plan's world frame (metres), computed once per (plan, step)."""

    index: int
    moving: str
    assembled: tuple[str, ...]
    part_pieces: tuple[np.ndarray, ...]  # the moving part's pieces in its reference frame
    fixed_pieces: dict[str, list[np.ndarray]]  # per assembled part, pieces in the plan world
    goal: np.ndarray  # 4x4: the reference frame at the goal (plan world); z against the insertion direction
    engaged_m: float  # how far the part travels inside its joint
    tcp_in_part: np.ndarray  # 4x4: the planned grasp, tool frame in the reference frame
    finger_opening_m: float


def collision_path(plan: Plan, preset: str = "plan") -> Path:
    """The plan's collision pieces file (``collision`` is relative to the plan folder), or for ``preset="paper"`` the
    lead-in pieces beside it (``mani-assembly assets build`` writes them for the shipped assemblies)."""
    if preset not in ASSEMBLY_PRESETS:
        raise ValueError(f"preset {preset!r} is not one of: {', '.join(ASSEMBLY_PRESETS)}")
    collision = (plan.path.parent / plan.raw["collision"]).resolve()
    if not collision.is_file():
        raise FileNotFoundError(f"{plan.path}: collision pieces {plan.raw['collision']!r} not found ({collision})")
    if preset == "paper":
        lead_in = collision.with_name(lead_in_collision_name(PRESETS["paper"].chamfer_mm))
        if not lead_in.is_file():
            raise FileNotFoundError(
                f"{plan.path}: preset 'paper' needs the lead-in pieces {lead_in.name} beside {collision} (the shipped "
                "assemblies have them; `mani-assembly assets build --set <assembly>` writes them)"
            )
        return lead_in
    return collision


def fixture_collision_path(plan: Plan) -> Path:
    """The plan's fixture pieces file, ``fixtures/collision.json`` beside the plan (as the fixtures' ``stl``)."""
    path = (plan.path.parent / "fixtures" / "collision.json").resolve()
    if not path.is_file():
        raise FileNotFoundError(
            f"{plan.path}: fixture collision pieces fixtures/collision.json not found ({path}); "
            "re-run mani-assembly plan"
        )
    return path


@lru_cache(maxsize=64)
def step_scene(plan_path: str, index: int, preset: str = "plan") -> StepScene:
    """Load and derive one step of a plan: pieces, meshes, the joint frame at the leading feature, engaged length."""
    plan = load_plan(plan_path)
    step = plan.steps[index]
    collision = collision_path(plan, preset)
    groups, _ = load_pieces(collision)
    missing = [n for n in (step.moving, *step.assembled) if n not in groups]
    if missing:
        raise ValueError(f"{collision}: no collision pieces for part(s) {missing} of plan {plan.name!r}")
    mesh_pose = {p.name: pose_to_matrix(p.assembled_pose) for p in plan.parts}
    moving_world = [transform_points(p, mesh_pose[step.moving]) for p in groups[step.moving]]
    fixed = {n: [transform_points(p, mesh_pose[n]) for p in groups[n]] for n in step.assembled}
    direction = np.asarray(step.insertion_direction, dtype=np.float64)
    goal = leading_feature_frame(np.concatenate(moving_world), direction)
    max_length = float(np.linalg.norm(step.insertion_path[-1, :3] - step.insertion_path[0, :3]))
    engaged = engaged_length(moving_world, [q for n in step.assembled for q in fixed[n]], direction, max_length)
    planned = planned_engagement(plan, index)
    if engaged < PLACEMENT_M and planned is not None and planned >= PLACEMENT_M:
        engaged = planned
    to_ref = np.linalg.inv(goal)
    return StepScene(
        index=index,
        moving=step.moving,
        assembled=tuple(step.assembled),
        part_pieces=tuple(transform_points(p, to_ref) for p in moving_world),
        fixed_pieces=fixed,
        goal=goal,
        engaged_m=engaged,
        tcp_in_part=to_ref @ mesh_pose[step.moving] @ np.asarray(step.grasp_moving),
        finger_opening_m=float(step.width_moving_m or 0.04),
    )


MATE_GAP_M = 0.0015
"""How close an assembled part comes to the moving part, assembled, to be one it mates with: the joints' clearance
(0.5 mm a side in the shipped plans) and a margin."""


def mating_parts(moving: list[np.ndarray], fixed: dict[str, list[np.ndarray]], gap: float = MATE_GAP_M) -> tuple:
    """The names in ``fixed`` (assembled parts' convex pieces, one frame) within ``gap`` of the ``moving`` part's
    pieces (the same frame, assembled), in ``fixed``'s order: the parts whose joints the moving part goes into."""
    mover = convex_manager(moving)
    return tuple(name for name, pieces in fixed.items() if not farther_than(mover, convex_manager(pieces), gap))


@lru_cache(maxsize=64)
def step_anchors(plan_path: str, index: int, preset: str = "plan") -> tuple[str, ...]:
    """The parts that locate step ``index``'s joint in a sub-assembly whose parts stand off their plan: the step's
    held part when the moving part meets it (or meets nothing), else the parts it meets (:func:`mating_parts`, on
    the scene's pieces, assembled): the two posts of a top beam held by its base beam, the arm a drone's prop goes
    on. Measured on the whole rollouts: every mate at once, equally, moved the plumber block's cap (its base and the
    shaft) off its base's holes, 11 of 20 against 17."""
    scene = step_scene(plan_path, index, preset)
    held = load_plan(plan_path).steps[index].held
    mates = mating_parts([transform_points(p, scene.goal) for p in scene.part_pieces], scene.fixed_pieces)
    return mates if mates and held not in mates else (held,)


def planned_engagement(plan: Plan, index: int) -> float | None:
    """Step ``index``'s engagement (m) as the planner measured it on the exact solids (its summary), or None.

    :func:`step_scene` measures on the physics pieces, counting the travel while they stand within 1 mm of the
    assembled parts: a joint drawn more than about 0.75 mm wider a side than its pin (a clearance hole; the gamepad at
    ``clearance=1.0``: its sticks 1.13 mm there, 7.70 on the solids) reads near nothing, and the step's success would
    ask for the seat itself. Where the pieces read under :data:`PLACEMENT_M` and the solids an insertion, the scene
    takes the solids' length; elsewhere it keeps the pieces', which every measured table used (no step of the six
    shipped plans or of ``generated-v1``, 315 in all, reads under it)."""
    steps = (plan.raw.get("summary") or {}).get("steps") or []
    if index >= len(steps) or steps[index].get("part") != plan.steps[index].moving:
        return None
    engaged_mm = steps[index].get("engaged_mm")
    return None if engaged_mm is None else float(engaged_mm) * 1e-3


def part_actor_frames(
    plan: Plan, part_pieces: dict[str, list[np.ndarray]], preset: str = "plan"
) -> dict[str, np.ndarray]:
    """Each part's actor frame in its CAD frame, for a scene of the whole assembly: a moving part's is the joint frame
    of its insertion step (as in ``AssemblyStep-v1``, so policies see the same frame); a part that no step moves (the
    first) has its pieces' bounding-box centre, axes as in CAD."""
    frames = {}
    assembled = {p.name: pose_to_matrix(p.assembled_pose) for p in plan.parts}
    for step in plan.steps:
        frames[step.moving] = (
            np.linalg.inv(assembled[step.moving]) @ step_scene(str(plan.path), step.index, preset).goal
        )
    for name, pieces in part_pieces.items():
        if name not in frames and name in assembled:
            pts = np.concatenate(pieces)
            frames[name] = np.eye(4)
            frames[name][:3, 3] = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    return frames


def resolve_step_plan(assembly: str | None, plan: str | Path | None, task_id: str = "AssemblyStep-v1") -> Plan:
    """The plan of ``assembly`` (a shipped name) or ``plan`` (a folder or plan.json); clear errors otherwise."""
    if (assembly is None) == (plan is None):
        raise ValueError(f"{task_id}: give exactly one of assembly=<name> or plan=<plan folder>")
    if assembly is not None:
        shipped = shipped_plans()
        if assembly not in shipped:
            raise ValueError(f"assembly {assembly!r} is not one of: {', '.join(shipped)}")
        return load_plan(assembly)
    return load_plan(resolve_plan_path(plan))
