"""The planner's grasp-oriented fixtures in the simulator: their pieces, their actors, and two checks that a part
rests in its fixture as the plan says.

A plan lists one fixture per part (``fixtures[]``, docs/plan_schema.md): a printable block (``stl``) standing on the
table at ``pose``, whose pocket holds the part at ``part_pose``. The fixtures' convex collision pieces (fixture frame)
are in ``fixtures/collision.json`` beside the plan. The planner verified each fixture with its own contact settings
(:func:`planners.fixtures.verify_fixture`); :func:`fixture_pocket_clear` and :func:`fixture_rest_drift` check the
shipped files again with the settings the assembly env runs with, so a fixture that would push its part out, or
let it slide, is caught before an episode starts.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any, NamedTuple

import fcl
import numpy as np
import sapien
import sapien.physx as physx
import trimesh
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.envs.utils.system.backend import parse_sim_and_render_backend
from mani_skill.utils.building.ground import build_ground
from mani_skill.utils.structs.types import SimConfig

from mani_assembly.cad import DEFAULT_CLEARANCE_M
from mani_assembly.geometry import load_pieces, pieces_use_pcm, transform_points
from mani_assembly.geometry.collide import Body, distance, fcl_convex, group_manager, pieces_body, sweep_clear
from mani_assembly.plans import Plan, pose_to_matrix
from mani_assembly.plans.steps import collision_path, fixture_collision_path
from mani_assembly.sim.actors import build_pieces_actor
from mani_assembly.sim.config import contact_sim_config
from mani_assembly.sim.settings import CONTACT_OFFSET, SIM_FREQ

CONTACT_OFFSET_PER_CLEARANCE = 0.4  # contact offset (m) per metre of clearance: 0.2 mm at 0.5 mm
"""Contact offset (m) per metre of joint clearance: a rim passing a rim at the clearance gets a ghost contact when
the pair's contact distance (twice the offset) exceeds the gap (docs/physics.md). Right where the other parts stand
at their planned poses (``AssemblyStep-v1``): the gap is the clearance."""
STACKED_CONTACT_OFFSET_PER_CLEARANCE = 0.25  # 0.125 mm at 0.5 mm: a contact distance of half the clearance
"""The same, where the other parts stand where they seated (``Assembly-v1``): a part through two or more of them meets
the clearance less their seat offsets, and the contact distance is kept to half the clearance, the other half left
to those offsets. At 0.4 the touching-faces plumber block's bolt_right (issue 26), 0.09 mm off the base hole's axis,
passed a sliver of the cap's hole rim 0.315 mm apart (FCL on the cooked hulls; the cap had seated 0.2 mm off that
axis), inside the 0.4 mm contact distance: PhysX (PCM off) gave the bolt's tip a face contact on the sliver's top face
(normal along the axis, separation -0.014 mm, 5.6 N), the bolt stopped 0.85 mm deep and the tracker's contact mode
walked it 6 mm aside, on every seed. The slider's base (its whole rollout, tests/test_real_cad.py) enters its pins
0.5 mm off their axes and completes at 0.25-0.4, not at 0.15-0.2."""
PART_DENSITY = 1200.0  # kg/m^3, printed plastic: the plan's ``mass_kg``
FIXTURE_COLOR = (0.82, 0.82, 0.78)
TABLE_COLOR = (0.55, 0.45, 0.35)
LIFT_MARGIN_M = 0.005  # the lift goes this far past the pocket's depth
LIFT_MIN_STEP_M = 0.0002  # the sweep's smallest step, as in the planner's fixture check: below half any clearance


class PocketCheck(NamedTuple):
    """The part in its fixture: at rest (``rest_distance_m``: the smallest signed distance between the part, shrunk
    by the planner's touching tolerance, and the fixture; < 0 is a penetration that deep) and lifted straight up
    (``lift_m``: how far it went before it was blocked; the full length when clear)."""

    clear: bool
    rest_distance_m: float
    lift_m: float
    lift_length_m: float


def load_fixture_pieces(plan: Plan) -> dict[str, list[np.ndarray]]:
    """Per part, its fixture's convex pieces (fixture frame, metres); a fixture without pieces is an error here
    rather than a part falling through its fixture later."""
    path = fixture_collision_path(plan)
    groups, _ = load_pieces(path)
    missing = [f.part for f in plan.fixtures if not groups.get(f.part)]
    if missing:
        raise ValueError(f"{path}: no collision pieces for the fixture(s) of {missing} (plan {plan.path})")
    return {f.part: groups[f.part] for f in plan.fixtures}


def load_part_pieces(plan: Plan, preset: str = "plan") -> tuple[dict[str, list[np.ndarray]], dict[str, Any]]:
    """The parts' physics pieces (CAD frame, metres) and the file's ``meta``, from the plan's ``collision`` file (or
    its lead-in twin for ``preset="paper"``, :func:`mani_assembly.plans.steps.collision_path`)."""
    path = collision_path(plan, preset)
    groups, meta = load_pieces(path)
    missing = [p.name for p in plan.parts if not groups.get(p.name)]
    if missing:
        raise ValueError(f"{path}: no collision pieces for part(s) {missing} (plan {plan.path})")
    return groups, meta


def part_actor_pieces(
    plan: Plan, part_pieces: dict[str, list[np.ndarray]], frame_in_cad: dict[str, np.ndarray]
) -> tuple[dict[str, list[np.ndarray]], dict[str, float]]:
    """Each part's collision pieces moved from its CAD frame into its actor frame (``frame_in_cad``), and the density
    (kg/m^3) that gives the part the plan's ``mass_kg`` over its pieces' hulls."""
    pieces, density = {}, {}
    for part in plan.parts:
        to_actor = np.linalg.inv(frame_in_cad[part.name])
        pieces[part.name] = [transform_points(p, to_actor) for p in part_pieces[part.name]]
        volume = sum(trimesh.convex.convex_hull(p).volume for p in part_pieces[part.name])
        density[part.name] = part.mass_kg / max(volume, 1e-12)
    return pieces, density


def assembly_sim_config_kwargs(meta: dict[str, Any], stacked: bool = False) -> dict[str, Any]:
    """The contact settings that depend on a plan's physics pieces, for :func:`mani_assembly.sim.config.
    contact_sim_config`: the contact offset stays below half the clearance the pieces keep (no ghost rim contacts),
    and PCM is on only where the pieces say so or are not exact prisms (PCM on for CoACD hulls, which can miss
    contact without it; off for exact prisms, docs/physics.md). ``stacked``: the parts stand where they seated, not
    at their planned poses (``Assembly-v1``), and the offset is :data:`STACKED_CONTACT_OFFSET_PER_CLEARANCE`'s."""
    pcm = pieces_use_pcm(meta)
    clearance = float(meta.get("clearance_m") or DEFAULT_CLEARANCE_M)
    per_clearance = STACKED_CONTACT_OFFSET_PER_CLEARANCE if stacked else CONTACT_OFFSET_PER_CLEARANCE
    return {"contact_offset": min(CONTACT_OFFSET, per_clearance * clearance), "enable_pcm": pcm}


def build_fixture_actor(
    scene,
    name: str,
    pieces: Sequence[np.ndarray],
    stl_path: str | Path,
    pose7: Sequence[float] | np.ndarray,
    color: Sequence[float] = (0.55, 0.55, 0.6),
):
    """A static ManiSkill actor of a fixture's exact pieces (fixture frame) at its pose; it looks like the printable
    STL, which is read only when the scene renders."""
    pose7 = np.asarray(pose7, dtype=np.float64)
    mesh = trimesh.load(stl_path, force="mesh") if scene.can_render() else None
    return build_pieces_actor(
        scene,
        name,
        pieces,
        body_type="static",
        color=color,
        visual_mesh=mesh,
        initial_pose=sapien.Pose(p=pose7[:3], q=pose7[3:]),
    )


def build_workcell(scene, workcell, plan: Plan, fixture_pieces: dict[str, list[np.ndarray]]) -> tuple:
    """The workcell's static bodies: the ground 0.75 m below the table's top, the table, and every fixture of the
    plan at its pose (``fixture_pieces``: :func:`load_fixture_pieces`). Returns ``(ground, table, fixtures)``,
    ``fixtures`` by part name."""
    top = float(workcell.table_center[2] + 0.5 * workcell.table_size[2])
    ground = build_ground(scene, floor_width=6, altitude=top - 0.75)
    builder = scene.create_actor_builder()
    builder.add_box_collision(half_size=0.5 * workcell.table_size)
    color = sapien.render.RenderMaterial(base_color=[*TABLE_COLOR, 1])
    builder.add_box_visual(half_size=0.5 * workcell.table_size, material=color)
    builder.initial_pose = sapien.Pose(p=workcell.table_center)
    table = builder.build_static("table")
    fixtures = {
        f.part: build_fixture_actor(scene, f"fixture_{f.part}", fixture_pieces[f.part], f.stl, f.pose, FIXTURE_COLOR)
        for f in plan.fixtures
    }
    return ground, table, fixtures


def _world_pieces(plan: Plan, part: str) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The part's pieces at its rest pose and its fixture's pieces at the fixture pose, both in the world."""
    fixture = plan.fixture(part)
    part_world = pose_to_matrix(fixture.part_pose)
    fixture_world = pose_to_matrix(fixture.pose)
    groups, _ = load_part_pieces(plan)
    placed = [transform_points(p, part_world) for p in groups[part]]
    block = [transform_points(p, fixture_world) for p in load_fixture_pieces(plan)[part]]
    return placed, block


def fixture_pocket_clear(plan: Plan, part: str) -> PocketCheck:
    """FCL: the part at its rest pose does not penetrate its fixture, and lifts straight up (world +z) by the pocket
    depth and 5 mm without touching it. The convention is the planner's (:mod:`mani_assembly.geometry.collide`): the
    fixture's pieces exact, the part's shrunk by the touching tolerance, so resting on the pocket floor is not a
    collision."""
    placed, block = _world_pieces(plan, part)
    moving = pieces_body(placed)
    fixed = group_manager([Body([fcl_convex(p) for p in block])])
    rest = distance(moving.manager, fixed)
    if rest <= 0.0:  # overlapping: how deep
        data = fcl.CollisionData(request=fcl.CollisionRequest(num_max_contacts=1000, enable_contact=True))
        moving.manager.collide(fixed, data, fcl.defaultCollisionCallback)
        rest = -max((c.penetration_depth for c in data.result.contacts), default=0.0)
    length = plan.fixture(part).pocket_depth_m + LIFT_MARGIN_M
    ok, travelled, _ = sweep_clear(moving, fixed, np.eye(4), np.array([0.0, 0.0, 1.0]), length, LIFT_MIN_STEP_M)
    return PocketCheck(bool(ok and rest >= 0.0), float(rest), float(travelled), float(length))


def _cpu_scene(sim_config: SimConfig) -> ManiSkillScene:
    """A one-scene ManiSkill scene on the CPU PhysX backend, no renderer, with ``sim_config``'s contact settings
    applied as an env applies them (ManiSkill's own ``_set_scene_config``), so the actors are built by the same
    code as in an env."""
    # ManiSkill's own code sets the global shape, body and scene configs (read when shapes and scenes are made)
    BaseEnv._set_scene_config(SimpleNamespace(sim_config=sim_config))
    backend = parse_sim_and_render_backend("physx_cpu", "none")
    scene = ManiSkillScene(
        [sapien.Scene([physx.PhysxCpuSystem()])], sim_config=sim_config, device=backend.device, backend=backend
    )
    scene.px.timestep = 1.0 / sim_config.sim_freq
    return scene


def fixture_rest_drift(plan: Plan, part: str, seconds: float = 2.0) -> float:
    """PhysX: how far (m) the part, dropped into its fixture at its rest pose, moves in ``seconds`` under gravity,
    with the contact settings of ``Assembly-v1`` (:func:`assembly_sim_config_kwargs`, stacked, at :data:`SIM_FREQ`): the
    largest displacement of any of its piece vertices from the start, over the whole run. The fixture is static on
    a ground plane at the table top (z = 0); the part is dynamic at 1200 kg/m^3."""
    groups, meta = load_part_pieces(plan)
    fixture = plan.fixture(part)
    contact = assembly_sim_config_kwargs(meta, stacked=True)
    config = contact_sim_config(sim_freq=SIM_FREQ, control_freq=SIM_FREQ, **contact)
    scene = _cpu_scene(config)
    build_ground(scene, altitude=0.0)
    build_fixture_actor(scene, f"fixture_{part}", load_fixture_pieces(plan)[part], fixture.stl, fixture.pose)
    start = pose_to_matrix(fixture.part_pose)
    actor = build_pieces_actor(
        scene,
        part,
        groups[part],
        density=PART_DENSITY,
        initial_pose=sapien.Pose(p=fixture.part_pose[:3], q=fixture.part_pose[3:]),
    )
    verts = np.concatenate(groups[part])
    origin = transform_points(verts, start)
    worst = 0.0
    for _ in range(int(round(seconds * SIM_FREQ))):
        scene.step()
        now = pose_to_matrix(actor.pose.raw_pose[0].numpy())
        worst = max(worst, float(np.linalg.norm(transform_points(verts, now) - origin, axis=1).max()))
    return worst
