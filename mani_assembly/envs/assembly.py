"""Assembly-v1: a whole planned multi-part assembly in one continuous two-arm rollout.

Two Pandas on the workcell's table, the printed fixtures as static bodies, every part resting in its fixture. The
plan's script (:mod:`mani_assembly.envs.assembly_script`) is executed by physics and joint position control: the arms
follow the planned joint paths, the fingers close on the parts, the parts are lifted out of their fixtures, the holding
arm holds the growing sub-assembly, and each insertion is run by the user's controller through the shared insertion
core (the object delta-pose actions of ``AssemblyStep-v1``, through the same admittance layer). Nothing is teleported
between steps: a part seated 0.3 mm off stays 0.3 mm off for the next step.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import sapien
import torch
import trimesh
from gymnasium import spaces
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.building.ground import build_ground
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from mani_assembly.envs.assembly_script import OPEN_FINGER_M, Operation, compile_script, interpolate_joints
from mani_assembly.envs.assembly_step import PART_COLORS, SUCCESS_ANGLE_DEG, SUCCESS_LATERAL, _matrix, _pose7
from mani_assembly.envs.insertion.arms import GRIPPER_LOW, ArmDriver, gripper_action
from mani_assembly.envs.insertion.core import ActionConfig, InsertionCore
from mani_assembly.envs.insertion.env import DEFAULT_ADMITTANCE
from mani_assembly.envs.insertion.interface import CoreViews
from mani_assembly.envs.insertion.sampling import (
    NOISE,
    episode_rng,
    quat_from_matrix,
    random_rotation,
    random_translation,
)
from mani_assembly.envs.transit_contacts import (
    COLLISION_FORCE_N,
    Body,
    PairContact,
    TransitState,
    is_expected,
    worst_unexpected,
)
from mani_assembly.frames import pose_matrices
from mani_assembly.geometry import transform_points
from mani_assembly.plans import load_workcell_spec, rotation_angle
from mani_assembly.plans.steps import resolve_step_plan, step_scene
from mani_assembly.protocol import (
    ASSEMBLY_PRESET,
    DEFAULT_NOISE_MODE,
    POSE_NOISE,
    SEAT_TOLERANCE_M,
    TRANSIT_CONTACT_MODES,
    TRANSIT_CONTACTS,
    check_noise_mode,
)
from mani_assembly.sim.actors import PiecesActorBuilder
from mani_assembly.sim.attach import detach, rigid_attach
from mani_assembly.sim.config import CONTROL_FREQ, SIM_FREQ, contact_sim_config
from mani_assembly.sim.contacts import contact_wrench, pair_forces, touching
from mani_assembly.sim.fixtures import (
    assembly_sim_config_kwargs,
    build_fixture_actor,
    load_fixture_pieces,
    load_part_pieces,
)

INSERTER, HOLDER = 0, 1  # agent order: robot_uids[0] inserts, robot_uids[1] holds
ROLES = ("inserter", "holder")
TRANSIT_STEP = 0.06  # rad per control step (1.5 rad/s at 25 Hz) for free motions
CONTACT_STEP = 0.015  # rad per control step near the parts: approach, lift
SLOW_SEGMENTS = ("approach", "lift")
SETTLE_STEPS = 12  # control steps a motion may take to come to rest at its last target
ARRIVED_RAD = 0.01  # joint error at which a motion has arrived
BLOCKED_RAD = 0.05  # joint error after settling that means the arm was stopped by a collision
GRASP_STEPS = (6, 25)  # fewest and most control steps the fingers close for (from wide open: 25)
RELEASE_STEPS = 8
ASSEMBLY_VIEW_OFFSET_M = np.array([-0.3, -0.25, 0.18])  # the close-up render camera, from the assembly area's centre
REGRASP_OPEN_M = 0.03
"""Each finger's opening (m) while the holding arm lets go of the sub-assembly and takes it again: wider than the
plan's 4 mm a side, which the sub-assembly's offset in the inserting hand closes; fully open (0.04), the stool's
holding finger touched the inserting hand at its step-2 regrasp (13-16 N at zero error)."""
LOCK_ROT_STIFFNESS = 1e6  # N m / rad
"""The rotation stiffness of the grasps' and the welds' locks, 100 times the step tasks' (``sim/attach.py``):
under gravity, with 1e4, PhysX let the chain hand - part - sub-assembly turn: the drone's arms hung 0.9-1.0 deg off
their seats by step 3, its hub hung from the inserting hand while the holding arm regrasped, and the next insertion
stalled 4-6 mm off the axis (0/20 at zero error); with 1e6 the welds stay within 0.01 deg."""
FINGER_EASE_M = 0.003  # each finger backs off this much once the grasp is locked
DISTURBED_M = 0.005  # a part waiting in its fixture that moved this far was knocked out of it
DISTURBED_DEG = 5.0  # or turned this far
TRANSIT_CHECK_EVERY = 2  # control steps between the contact checks of a transit (moves and the retreat)
OTHER_BODY = Body("other", "")
RETREAT_M = 0.05
FAILURE_REASONS = ("grasp_missed", "collision_in_transit", "insertion_stuck", "part_dropped", "timeout")
FIXTURE_COLOR = (0.82, 0.82, 0.78)
TABLE_COLOR = (0.55, 0.45, 0.35)


def _pose(m: np.ndarray) -> Pose:
    return Pose.create(torch.as_tensor(_pose7(m), dtype=torch.float32)[None])


def _set_gravity(actor, on: bool) -> None:
    for obj in actor._objs:
        obj.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent).disable_gravity = not on


def script_time_limit(script: list[Operation], insertion_horizon: int) -> int:
    """Control steps a whole script may take before ``timeout``: twice its motions (at the slow rate, plus settling),
    closings, releases, retreat and every insertion's horizon."""
    n = 0
    for op in script:
        if op.kind == "move":
            n += len(interpolate_joints(op.q, CONTACT_STEP)) + SETTLE_STEPS
        n += {"grasp": GRASP_STEPS[1], "release": RELEASE_STEPS, "insert": insertion_horizon, "retreat": 30}.get(
            op.kind, 0
        )
    return 2 * n


@register_env("Assembly-v1", max_episode_steps=20000)
class AssemblyEnv(CoreViews, BaseEnv):
    """
    **Task Description:**
    A whole assembly of a plan (the six benchmark assemblies, or a user's plan) in one episode: two Pandas at the
    workcell's base poses (``tasks/workcell.json``: ``robot_uids[0]`` inserts, ``robot_uids[1]`` holds), the printed
    fixtures of ``tasks/<assembly>/fixtures/`` as static bodies (their exact convex pieces), every part resting in its
    fixture. The plan is run as a script of operations:

    - **motions** follow the plan's joint paths (``setup`` and each step's ``segments``), interpolated at 1.5 rad/s
      (0.375 rad/s for approaches and lifts), under joint position control; an arm that cannot reach its target
      (blocked by a collision) fails the episode with ``collision_in_transit``;
    - **grasps**: the fingers close on the part in its fixture; when both fingers touch it the grasp becomes rigid
      where the part really is in the hand (a locked D6 joint, as in the peg task; the fingers then ease off 3 mm, and
      gravity acts on the part and on the sub-assembly it joins unless ``carried_gravity=False``). Fingers that close
      without touching both sides fail the episode with ``grasp_missed``. The holding arm takes the first part and
      holds the growing sub-assembly; a part that is inserted is welded to the sub-assembly where it stands (grasps
      and welds: locks 100 times stiffer in rotation than the step tasks', :data:`LOCK_ROT_STIFFNESS`);
    - **pose error**, drawn per step (up to ``pose_noise_pos`` 4 mm and ``pose_noise_rot_deg`` 4 deg, in the tool
      frame, as in the step task), where ``noise_mode`` puts it: ``"in_hand"`` (default, the benchmark's), once the
      part has been lifted out of its fixture its grasp is shifted by the error, and the controller knows the grasp as
      it closed on the part in its fixture, not the error (the policy observes the true part pose); ``"hidden"``, the
      same physical error, and the policy observes only the believed pose (tool pose through the known grasp);
      ``"observation"`` (unranked: a blind push passes it), the grasp stays as it closed and the controller's grasp,
      hence every observed pose of the held part (``observed_held_pose``, the ``part_pose`` observation), carries the
      error;
    - **insertions** (the plan's ``insert`` segments) are the user's: ``env.step(action)`` takes an object delta pose
      ``[-1, 1]^6`` in the world frame, exactly as ``AssemblyStep-v1``; actions are ignored in every other operation
      (``env.inserting`` says when they count). The goal moves with the held part. An insertion succeeds when the part
      is seated: its joint frame within 0.3 mm of the full engaged depth, 2 mm of the axis and 10 deg of its
      assembled orientation; after ``insertion_horizon`` control steps without that it fails with
      ``insertion_stuck``;
    - then release, the next step, and at the end a 5 cm retreat of the inserting arm.

    Every second control step of a transit (the plan's moves and the retreat) the contacts are read: one the plan does
    not expect (:mod:`mani_assembly.envs.transit_contacts`: arm against arm, a link against a part it does not work
    on, a carried part against anything but its hand) above 10 N fails the episode with ``collision_in_transit``,
    naming both bodies and the force (or, with ``transit_contacts="record"``, is recorded in :meth:`report`);
    an arm that settles more than 0.05 rad short of a target fails it with that reason too. A part
    waiting in its fixture that is knocked more than 5 mm or 5 deg out of place fails it with ``part_dropped``.
    ``info``: ``success`` (the whole assembly), ``fail``, ``step`` (the current step), ``steps_done``, ``inserting``,
    ``depth``/``lateral`` of the current insertion; :meth:`report` gives the per-step outcomes and the first failure
    with its reason, as JSON-ready data. CPU, one env per process.
    """

    TASK_ID = "Assembly-v1"
    SUPPORTED_ROBOTS = [("panda", "panda")]
    SUPPORTED_REWARD_MODES = ("sparse", "none")
    agent: object

    def __init__(
        self,
        *args,
        assembly: str | None = None,
        plan: str | Path | None = None,
        robot_uids=("panda", "panda"),
        pose_noise_pos: float = POSE_NOISE["position_m"],
        pose_noise_rot_deg: float = POSE_NOISE["rotation_deg"],
        noise_mode: str = DEFAULT_NOISE_MODE,
        preset: str = ASSEMBLY_PRESET,
        insertion_horizon: int = 100,
        action_pos_scale: float = 0.01,
        action_rot_scale: float = 0.1,
        admittance=DEFAULT_ADMITTANCE,
        command_lead: float = 0.01,
        follow_held: bool = True,
        wide_regrasp: bool = True,
        transit_contacts: str = TRANSIT_CONTACTS,
        carried_gravity: bool = True,
        **kwargs,
    ):
        """``assembly``: a shipped assembly, or ``plan``: a plan folder or plan.json; the insertion knobs are those
        of ``AssemblyStep-v1``; ``insertion_horizon``: control steps per insertion; ``follow_held``: the insertion's
        joint moves with the held part at every control step (False: it stays where it was at the start);
        ``wide_regrasp``: the holding arm opens each finger to :data:`REGRASP_OPEN_M` when it regrasps (False: the
        plan's opening, 4 mm a side, which the sub-assembly's offset in the inserting hand closes: at zero error the
        drone's regrasp then knocks its arm_north and jams);
        ``noise_mode``: ``"in_hand"``, ``"hidden"`` or ``"observation"``, where the pose error goes (see the class
        docstring);
        ``preset``: the joint geometry, ``"plan"`` (sharp holes) or ``"paper"`` (2 mm lead-ins), as in
        ``AssemblyStep-v1``;
        ``transit_contacts``: what a transit's contact the plan does not expect does, ``"fail"`` the episode
        (``collision_in_transit``, the default: the six shipped plans have none at zero error, ``docs/assembly.md``)
        or ``"record"`` it in :meth:`report` and go on;
        ``carried_gravity``: gravity acts on the parts the arms carry and on the sub-assembly (False: a part is
        weightless from its grasp on, as in the tables measured before 2026-12-24)."""
        if transit_contacts not in TRANSIT_CONTACT_MODES:
            raise ValueError(f"transit_contacts {transit_contacts!r} is not one of: {', '.join(TRANSIT_CONTACT_MODES)}")
        self.transit_contacts = transit_contacts
        self.noise_mode = check_noise_mode(noise_mode, "Assembly-v1")
        self.plan = resolve_step_plan(assembly, plan, task_id="Assembly-v1")
        if tuple(robot_uids) not in [tuple(r) for r in self.SUPPORTED_ROBOTS]:
            raise ValueError(f"Assembly-v1: robot_uids {robot_uids!r} is not one of {self.SUPPORTED_ROBOTS}")
        if kwargs.get("num_envs", 1) != 1 or kwargs.get("sim_backend", "cpu") not in ("cpu", "physx_cpu", "auto"):
            raise ValueError("Assembly-v1 runs one env per process on the CPU (num_envs=1, sim_backend='cpu')")
        kwargs["sim_backend"] = "cpu"
        kwargs.setdefault("control_mode", "pd_joint_pos")
        if kwargs["control_mode"] != "pd_joint_pos":
            raise ValueError(
                f"Assembly-v1 drives both arms by joint targets; got control_mode={kwargs['control_mode']!r}"
            )
        self.workcell = load_workcell_spec(self.plan.workcell)
        self.fixture_pieces = load_fixture_pieces(self.plan)
        self.preset = preset
        self.part_pieces, self.collision_meta = load_part_pieces(self.plan, preset)
        self.assembled_pose = {p.name: _matrix(p.assembled_pose) for p in self.plan.parts}  # CAD frames, assembled
        # what every scene build needs of the parts, computed once (each seeded reset rebuilds the scene, below): the
        # actor frames, the pieces in them and the density that gives each part the plan's mass (289 hulls for the
        # drone); the visual meshes, read from disk, on the first build that renders
        self._visual_meshes: dict[str, trimesh.Trimesh] = {}
        self.frame_in_cad = self._part_frames(self.part_pieces)
        self._actor_pieces, self._density = {}, {}
        for part in self.plan.parts:
            pieces = self.part_pieces[part.name]
            to_actor = np.linalg.inv(self.frame_in_cad[part.name])
            self._actor_pieces[part.name] = [transform_points(p, to_actor) for p in pieces]
            volume = sum(trimesh.convex.convex_hull(p).volume for p in pieces)
            self._density[part.name] = part.mass_kg / max(volume, 1e-12)
        self.script = compile_script(self.plan)
        self.pose_noise_pos = float(pose_noise_pos)
        self.pose_noise_rot = np.deg2rad(pose_noise_rot_deg)
        self.insertion_horizon = int(insertion_horizon)
        self.follow_held = bool(follow_held)
        self.wide_regrasp = bool(wide_regrasp)
        self.carried_gravity = bool(carried_gravity)
        self.time_limit = script_time_limit(self.script, self.insertion_horizon)
        self.action_pos_scale, self.action_rot_scale = float(action_pos_scale), float(action_rot_scale)
        self.admittance = admittance if admittance is None or admittance.enabled else None
        self._actions = ActionConfig(self.action_pos_scale, self.action_rot_scale, self.admittance, float(command_lead))
        kwargs.setdefault("enhanced_determinism", True)
        super().__init__(*args, robot_uids=tuple(robot_uids), reconfiguration_freq=0, **kwargs)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        self.action_space = self.single_action_space

    def reset(self, seed=None, options=None):
        """A seeded reset rebuilds the scene, so that a seed gives the same rollout whatever ran before it: PhysX
        keeps contact and solver state across teleports, the parts settled in their fixtures micrometres differently
        after other episodes, and the rollout drifted apart (the drone's seed 2: every seat depth, one insertion 20
        control steps against 29). About 0.3 CPU s (ManiSkill's garbage collection 0.2 s of it); an unseeded reset,
        the next instance of the same run, keeps the scene."""
        if seed is not None:
            options = {**(options or {}), "reconfigure": True}
        return super().reset(seed=seed, options=options)

    # ------------------------------------------------------------------ configuration
    @property
    def _default_sim_config(self):
        return contact_sim_config(
            sim_freq=SIM_FREQ, control_freq=CONTROL_FREQ, **assembly_sim_config_kwargs(self.collision_meta)
        )

    @property
    def _default_sensor_configs(self):
        return []

    @property
    def _default_human_render_camera_configs(self):
        """Two views, tiled side by side in every rendered frame: the workcell (both arms, the fixtures, the assembly
        area), and a close-up of the assembly area, where the parts go together (in the first they are a few pixels)."""
        cell = sapien_utils.look_at(eye=[1.25, -0.3, 0.65], target=[0.3, 0.0, 0.22])
        target = self.workcell.assembly_pose[:3, 3]
        close = sapien_utils.look_at(eye=(target + ASSEMBLY_VIEW_OFFSET_M).tolist(), target=target.tolist())
        return [
            CameraConfig("render_camera", pose=cell, width=384, height=288, fov=1.0, near=0.01, far=10),
            CameraConfig("assembly_camera", pose=close, width=384, height=288, fov=1.0, near=0.01, far=10),
        ]

    # ------------------------------------------------------------------ loading
    def _load_agent(self, options: dict):
        poses = [sapien.Pose(self.workcell.arms[role].base_pose) for role in ROLES]
        super()._load_agent(options, poses)
        self.arms = [self.agent.agents[INSERTER], self.agent.agents[HOLDER]]
        self.inserter_driver = ArmDriver(self.arms[INSERTER], "panda", self.device, False)
        self.insertion = InsertionCore(1, self.device, self._actions, CONTROL_FREQ, SIM_FREQ, self.noise_mode)

    def _load_scene(self, options: dict):
        wc = self.workcell
        top = float(wc.table_center[2] + 0.5 * wc.table_size[2])
        ground = build_ground(self.scene, floor_width=6, altitude=top - 0.75)
        table = self.scene.create_actor_builder()
        table.add_box_collision(half_size=0.5 * wc.table_size)
        table.add_box_visual(
            half_size=0.5 * wc.table_size, material=sapien.render.RenderMaterial(base_color=[*TABLE_COLOR, 1])
        )
        table.initial_pose = sapien.Pose(p=wc.table_center)
        self.table = table.build_static("table")
        self.fixtures = {}
        for fixture in self.plan.fixtures:
            self.fixtures[fixture.part] = build_fixture_actor(
                self.scene,
                f"fixture_{fixture.part}",
                self.fixture_pieces[fixture.part],
                fixture.stl,
                fixture.pose,
                FIXTURE_COLOR,
            )
        self.parts = {}
        far = sapien.Pose(p=[0.0, 0.0, -2.0])
        for k, part in enumerate(self.plan.parts):
            builder = PiecesActorBuilder().set_scene(self.scene)
            builder.add_convex_pieces(self._actor_pieces[part.name], density=self._density[part.name])
            if self.scene.can_render():
                if part.name not in self._visual_meshes:
                    mesh = trimesh.load(part.mesh, force="mesh")
                    mesh.apply_scale(part.mesh_scale)
                    mesh.apply_transform(np.linalg.inv(self.frame_in_cad[part.name]))
                    self._visual_meshes[part.name] = mesh
                builder.add_mesh_visual(self._visual_meshes[part.name], PART_COLORS[k % len(PART_COLORS)])
            builder.initial_pose = far
            self.parts[part.name] = builder.build(f"part_{part.name}")
        self.finger_links = [[link for link in arm.robot.get_links() if "finger" in link.name] for arm in self.arms]
        self._finger_entities = [frozenset(link._objs[0].entity for link in links) for links in self.finger_links]
        self._robot_entities = [frozenset(link._objs[0].entity for link in arm.robot.get_links()) for arm in self.arms]
        self._bodies = self._label_bodies(ground)

    def _label_bodies(self, ground) -> dict:
        """Every entity a transit's contact check may meet, labelled for :mod:`transit_contacts`."""
        bodies = {ground._objs[0]: Body("ground", "ground"), self.table._objs[0]: Body("table", "table")}
        for name, actor in self.fixtures.items():
            bodies[actor._objs[0]] = Body("fixture", name)
        for name, actor in self.parts.items():
            bodies[actor._objs[0]] = Body("part", name)
        for i, arm in enumerate(self.arms):
            for link in arm.robot.get_links():
                hand = "finger" in link.name or "hand" in link.name
                bodies[link._objs[0].entity] = Body("arm", link.name, arm=i, hand=hand)
        return bodies

    def _part_frames(self, groups: dict) -> dict[str, np.ndarray]:
        """Each part's actor frame in its CAD frame: a moving part's is the joint frame of its insertion step (as in
        ``AssemblyStep-v1``, so policies see the same frame); the first part's is its pieces' bounding-box centre."""
        frames = {}
        assembled = self.assembled_pose
        for step in self.plan.steps:
            spec = step_scene(str(self.plan.path), step.index, self.preset)
            frames[step.moving] = np.linalg.inv(assembled[step.moving]) @ spec.goal
        for name, pieces in groups.items():
            if name not in frames and name in assembled:
                pts = np.concatenate(pieces)
                frames[name] = np.eye(4)
                frames[name][:3, 3] = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        return frames

    # ------------------------------------------------------------------ episodes
    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        seed = int(self._episode_seed[0]) if self._episode_seed is not None else 0
        home = np.concatenate([self.workcell.home_q, [OPEN_FINGER_M, OPEN_FINGER_M]])
        for arm in self.arms:
            arm.robot.set_qpos(torch.as_tensor(home, dtype=torch.float32)[None])
            arm.robot.set_qvel(torch.zeros((1, 9)))
        self.rest_pose, self.rest_pq = {}, {}
        moved = {options.get("miss_grasp")} if options.get("miss_grasp") is not None else set()
        for fixture in self.plan.fixtures:
            m = _matrix(fixture.part_pose) @ self.frame_in_cad[fixture.part]
            if fixture.part in moved:  # a forced miss (tests): the part lies in the table's far corner
                m = m.copy()
                m[:2, 3] = self.workcell.table_center[:2] + 0.5 * self.workcell.table_size[:2] - 0.15
                m[2, 3] -= float(fixture.size_m[2]) - fixture.pocket_depth_m
            self.rest_pose[fixture.part] = m
            self.rest_pq[fixture.part] = (m[:3, 3].copy(), quat_from_matrix(m[:3, :3]))
            actor = self.parts[fixture.part]
            _set_gravity(actor, True)
            actor.set_pose(_pose(m))
            actor.set_linear_velocity(torch.zeros((1, 3)))
            actor.set_angular_velocity(torch.zeros((1, 3)))
        if moved - set(self.parts):
            raise ValueError(f"miss_grasp {sorted(moved)} is not a part of {self.plan.name!r}: {', '.join(self.parts)}")
        rng = episode_rng(seed, NOISE)
        self.noise = [
            (random_translation(rng, self.pose_noise_pos), random_rotation(rng, self.pose_noise_rot))
            for _ in self.plan.steps
        ]
        for grip in getattr(self, "grips", [None, None]):
            if grip is not None:
                detach(grip)
        for weld in getattr(self, "welds", {}).values():
            detach(weld)
        self.grips: list = [None, None]
        self.carried: list[str | None] = [None, None]
        self.welds: dict = {}
        self.q_target = [home[:7].copy(), home[:7].copy()]
        self.finger_target = [OPEN_FINGER_M, OPEN_FINGER_M]
        self.step_results = [
            {"step": s.index, "moving": s.moving, "success": None, "reason": None} for s in self.plan.steps
        ]
        self.failure: dict | None = None
        self._transit_cache: tuple = (-1, None, {})  # (op index, TransitState, pair verdicts) of the last check
        self.transit_collisions: list[dict] = []  # recorded (transit_contacts="record"): pair, step, segment, peak N
        self.finished = False
        self.control_steps = 0
        self.insertion_started = False
        self.current_step = 0
        self.op_index = 0
        self._set_insertion_instance(0, nominal=True)
        self._start_operation(0)

    # ------------------------------------------------------------------ the script
    @property
    def operation(self) -> Operation | None:
        return self.script[self.op_index] if self.op_index < len(self.script) else None

    @property
    def inserting(self) -> bool:
        """Whether the next ``step`` applies its action (an insertion is running)."""
        op = self.operation
        return op is not None and op.kind == "insert" and self.failure is None

    def _start_operation(self, index: int) -> None:
        self.op_index, self.op_steps = index, 0
        op = self.operation
        if op is None:
            self.finished = True
            return
        if op.step >= 0:
            self.current_step = op.step
        arm = ROLES.index(op.arm)
        self.insertion_started = False
        if op.kind == "move":
            max_step = CONTACT_STEP if op.segment in SLOW_SEGMENTS else TRANSIT_STEP
            self.targets = interpolate_joints(op.q, max_step, start=self.q_target[arm])
            if self.carried[arm] is None:  # empty-handed: the plan's opening, or wider to regrasp (wide_regrasp)
                regrasp = self.wide_regrasp and op.step >= 0 and op.arm == "holder"
                self.finger_target[arm] = REGRASP_OPEN_M if regrasp else op.finger_opening_m
        elif op.kind == "release":
            if self.grips[arm] is not None:
                detach(self.grips[arm])
            self.grips[arm], self.carried[arm] = None, None
            self.finger_target[arm] = op.finger_opening_m
        elif op.kind == "grasp":
            self.finger_target[arm] = GRIPPER_LOW
        elif op.kind == "insert":
            self._set_insertion_instance(op.step, nominal=False)
            self.insertion_started = True
        elif op.kind == "retreat":
            self.targets = self._retreat_targets()

    def _advance(self) -> None:
        self._start_operation(self.op_index + 1)

    def _fail(self, reason: str, detail: str) -> None:
        step = self.current_step
        self.failure = {"step": step, "reason": reason, "detail": detail}
        if self.step_results[step]["success"] is None:
            self.step_results[step].update(success=False, reason=reason)

    # ------------------------------------------------------------------ the insertion instance
    def _set_insertion_instance(self, index: int, nominal: bool) -> None:
        """Hand step ``index`` to the insertion core: the goal from where the held part really is (or, before any
        part is held, from the plan), the grasp as it closed as the controller's belief (under ``"observation"`` with
        the step's error), the measured grasp as the truth."""
        step = self.plan.steps[index]
        spec = step_scene(str(self.plan.path), index, self.preset)
        held_goal = self.assembled_pose[step.held] @ self.frame_in_cad[step.held]
        moving_goal = spec.goal
        if nominal:
            goal = moving_goal
        else:
            held_now = pose_matrices(self.parts[step.held].pose.raw_pose.double())[0].numpy()
            goal = held_now @ np.linalg.inv(held_goal) @ moving_goal
        engaged = spec.engaged_m
        pre = max(0.005, float(step.insertion_length_m) - engaged)
        f32 = dict(dtype=torch.float32, device=self.device)
        idx = torch.zeros(1, dtype=torch.long)
        error = np.zeros((2, 3))
        if not nominal and self.noise_mode == "observation":
            error = np.stack(self.noise[index])
        self.insertion.set_instance(
            idx,
            torch.as_tensor(_pose7(goal), **f32)[None],
            torch.as_tensor(-goal[:3, 2], **f32)[None],
            torch.tensor([engaged], **f32),
            torch.tensor([pre], **f32),
            torch.tensor([pre], **f32),
            self.closed_grasp if not nominal else torch.as_tensor(_pose7(spec.tcp_in_part), **f32)[None],
            torch.as_tensor(error[:1], **f32),
            torch.as_tensor(error[1:], **f32),
        )
        self.insertion.success_depth[:] = max(1e-4, engaged - SEAT_TOLERANCE_M)
        self.engaged = engaged
        self.insertion.success_lateral[:] = SUCCESS_LATERAL
        self.insertion.success_angle[:] = np.deg2rad(SUCCESS_ANGLE_DEG)
        self.moving = self.parts[step.moving]
        if not nominal:
            tcp = self.arms[INSERTER].tcp.pose
            self.insertion.true_grasp[:] = (tcp.inv() * self.moving.pose).raw_pose
            self.insertion.reset_motion(idx, tcp, self.moving.pose)
            self.held_at = self.parts[step.held].pose

    # ------------------------------------------------------------------ actions
    def _step_action(self, action):
        op = self.operation
        if op is not None and self.failure is None:
            arm = ROLES.index(op.arm)
            if op.kind in ("move", "retreat"):
                self.q_target[arm] = self.targets[min(self.op_steps, len(self.targets) - 1)]
            elif op.kind == "insert" and action is not None:
                q = self.inserter_driver.arm_ik_solve(self.tool_target_of(action), self.arms[INSERTER].robot.get_qpos())
                self.q_target[INSERTER] = q[0].cpu().numpy()
        actions = {}
        for i in range(len(self.arms)):
            gripper = gripper_action(torch.tensor([[self.finger_target[i]]], dtype=torch.float64))
            arm_q = torch.as_tensor(self.q_target[i], dtype=torch.float64)[None]
            actions[f"panda-{i}"] = torch.cat([arm_q, gripper], dim=1).float()
        return super()._step_action(actions)

    def _after_control_step(self):
        self.control_steps += 1
        self.insertion_started = False
        op = self.operation
        if op is None or self.failure is not None:
            return
        self.op_steps += 1
        arm = ROLES.index(op.arm)
        if op.kind in ("move", "retreat"):
            if self.op_steps % TRANSIT_CHECK_EVERY == 0:
                self._check_transit(op)
                if self.failure is not None:
                    return
            if self.op_steps >= len(self.targets):
                error = float(np.abs(self._arm_q(arm) - self.targets[-1]).max())
                if error <= ARRIVED_RAD or self.op_steps >= len(self.targets) + SETTLE_STEPS:
                    if error > BLOCKED_RAD:
                        return self._fail(
                            "collision_in_transit", f"{op.arm} {op.segment} stopped {error:.3f} rad short"
                        )
                    if op.kind == "retreat":
                        self._check_assembled()
                    elif op.segment == "lift" and op.arm == "inserter" and self.carried[arm] is not None:
                        if self.noise_mode != "observation":  # a physical error: in_hand, hidden
                            self._apply_in_hand_error(op.step)
                    self._check_waiting_parts()
                    if self.failure is None:
                        self._advance()
        elif op.kind == "grasp":
            self._update_grasp(op, arm)
        elif op.kind == "release":
            if self.op_steps >= RELEASE_STEPS:
                self._advance()
        elif op.kind == "insert":
            tcp = self.arms[INSERTER].tcp.pose
            wrench = contact_wrench(self.scene, self.moving, tcp.p, 1.0 / SIM_FREQ, self._robot_entities[INSERTER])
            self.insertion.after_control_step(wrench, tcp)
            if self.follow_held:
                held_now = self.parts[self.plan.steps[op.step].held].pose
                self.insertion.move_instance(held_now * self.held_at.inv())  # the joint moves with the sub-assembly
                self.held_at = held_now
            result = self.insertion.evaluate(self.moving.pose.raw_pose)
            if bool(result["success"][0]):
                self._weld(self.plan.steps[op.step])
                short = 1e3 * (self.engaged - float(result["depth"][0]))
                self.step_results[op.step].update(
                    success=True, reason=None, control_steps=self.op_steps, depth_short_mm=round(short, 3)
                )
                self._advance()
            elif self.op_steps >= self.insertion_horizon:
                d, lat = 1e3 * float(result["depth"][0]), 1e3 * float(result["lateral"][0])
                need = 1e3 * float(self.insertion.success_depth[0])
                self._fail("insertion_stuck", f"depth {d:.1f} mm of {need:.1f}, lateral {lat:.1f} mm")
        if self.failure is None and self.control_steps >= self.time_limit:
            self._fail("timeout", f"{self.control_steps} control steps")

    def _arm_q(self, arm: int) -> np.ndarray:
        return self.arms[arm].robot.get_qpos()[0, :7].cpu().numpy()

    def _update_grasp(self, op: Operation, arm: int) -> None:
        low, high = GRASP_STEPS
        if self.op_steps < low:
            return
        fingers = self.arms[arm].robot.get_qvel()[0, 7:].abs().max()
        if float(fingers) > 1e-3 and self.op_steps < high:
            return
        part = self.parts[op.part]
        touched = touching(self.scene, part._objs[0], self._finger_entities[arm])
        opening = float(self.arms[arm].robot.get_qpos()[0, 7:].sum())
        if len(touched) < 2:
            return self._fail(
                "grasp_missed",
                f"{op.arm} closed to {opening * 1e3:.1f} mm on {op.part} (planned {op.width_m * 1e3:.1f} mm), "
                f"{len(touched)} finger(s) touching",
            )
        tcp = self.arms[arm].tcp
        if not self.carried_gravity:
            _set_gravity(part, False)
        self.grips[arm] = rigid_attach(
            self.scene, tcp, part, (tcp.pose.inv() * part.pose).sp, rotation_stiffness=LOCK_ROT_STIFFNESS
        )
        if arm == INSERTER:  # what the controller will believe: the grasp as it closed on the located part
            self.closed_grasp = (part.pose.inv() * tcp.pose).raw_pose.clone()
        self.carried[arm] = op.part
        # the fingers ease off to just clear the part: their squeeze would fight the locked joint (PhysX then lets the
        # part creep in the hand under fast motions, measured ~1 deg over one transfer)
        self.finger_target[arm] = float(self.arms[arm].robot.get_qpos()[0, 7:].max()) + FINGER_EASE_M
        self._advance()

    def _apply_in_hand_error(self, index: int) -> None:
        """Shift the inserting grasp by the step's drawn error (tool frame), the part now clear of its fixture."""
        t, r = self.noise[index]
        if not np.any(t) and not np.any(r):
            return
        error = np.eye(4)
        error[:3, :3] = trimesh.transformations.rotation_matrix(np.linalg.norm(r), r if np.any(r) else [0, 0, 1])[
            :3, :3
        ]
        error[:3, 3] = t
        joint = self.grips[INSERTER]._objs[0]
        in_tcp = joint.get_pose_in_parent().to_transformation_matrix()
        joint.set_pose_in_parent(sapien.Pose(error @ in_tcp))

    def _weld(self, step) -> None:
        """The seated part joins the sub-assembly where it stands: locked to the part the holding arm holds."""
        held, moving = self.parts[step.held], self.parts[step.moving]
        self.welds[step.moving] = rigid_attach(
            self.scene, held, moving, (held.pose.inv() * moving.pose).sp, rotation_stiffness=LOCK_ROT_STIFFNESS
        )

    def _check_waiting_parts(self) -> None:
        """Fail with ``part_dropped`` when a part not yet grasped moved or turned in its fixture (read from the
        PhysX body's pose: this runs every other transit step)."""
        waiting = [name for name in self.parts if not self._ever_grasped(name)]  # held, welded, inserted: not waiting
        for name in waiting:
            now = self.parts[name]._objs[0].get_pose()
            rest_p, rest_q = self.rest_pq[name]
            moved = float(np.linalg.norm(now.p - rest_p))
            turned = float(np.degrees(2 * np.arccos(min(1.0, abs(float(np.dot(now.q, rest_q)))))))
            if moved > DISTURBED_M or turned > DISTURBED_DEG:
                return self._fail(
                    "part_dropped", f"{name} moved {moved * 1e3:.1f} mm and turned {turned:.1f} deg in its fixture"
                )

    def _transit_state(self, op: Operation) -> TransitState:
        """What the plan lets touch what during the move ``op`` (see :mod:`transit_contacts`)."""
        assembled = frozenset({self.plan.first_part, *self.welds})
        hand_parts = []
        for arm, role in enumerate(ROLES):
            parts = {self.carried[arm]}
            later = (o for o in self.script[self.op_index + 1 :] if o.arm == role and o.kind == "grasp")
            parts.add(next((o.part for o in later), None))  # the part it is about to grasp
            for o in reversed(self.script[: self.op_index + 1]):  # the part it last let go of
                if o.arm == role and o.kind in ("grasp", "release"):
                    parts.add(o.part if o.kind == "release" else None)
                    break
            parts.discard(None)
            hand_parts.append(frozenset(parts | assembled if parts & assembled else parts))
        resting = {name for name in self.parts if not self._ever_grasped(name)}
        if op.segment == "lift" and self.carried[ROLES.index(op.arm)] is not None:
            resting.add(self.carried[ROLES.index(op.arm)])
        return TransitState(assembled, tuple(hand_parts), frozenset(resting))

    def _check_transit(self, op: Operation) -> None:
        """The strongest contact of the last physics step the plan does not expect, above ``COLLISION_FORCE_N``,
        fails the episode naming both bodies (``transit_contacts="fail"``) or is recorded; then a waiting part
        knocked in its fixture fails it."""
        if self._transit_cache[0] != self.op_index:  # what may touch what changes only between operations
            self._transit_cache = (self.op_index, self._transit_state(op), {})
        _, state, verdicts = self._transit_cache
        bodies = self._bodies

        def unexpected(a, b) -> bool:  # per pair of entities, once per operation
            if (a, b) not in verdicts:
                contact = PairContact(bodies.get(a, OTHER_BODY), bodies.get(b, OTHER_BODY), 0.0)
                verdicts[(a, b)] = not is_expected(contact, state)
            return verdicts[(a, b)]

        contacts = [
            PairContact(bodies.get(a, OTHER_BODY), bodies.get(b, OTHER_BODY), force)
            for a, b, force in pair_forces(self.scene, 1.0 / SIM_FREQ, keep=unexpected)
        ]
        worst = worst_unexpected(contacts, state, COLLISION_FORCE_N)
        if worst is not None:
            names, segment = [worst.a.label(ROLES), worst.b.label(ROLES)], f"{op.arm} {op.segment or op.kind}"
            if self.transit_contacts == "fail":
                return self._fail(
                    "collision_in_transit",
                    f"{segment}: {names[0]} against {names[1]}, {worst.force_n:.0f} N (a contact the plan does not "
                    f"expect; the limit is {COLLISION_FORCE_N:.0f} N)",
                )
            seen = next(
                (
                    c
                    for c in self.transit_collisions
                    if (c["step"], c["segment"], c["bodies"]) == (self.current_step, segment, names)
                ),
                None,
            )
            if seen is None:
                self.transit_collisions.append(
                    {
                        "step": self.current_step,
                        "segment": segment,
                        "bodies": names,
                        "force_n": round(worst.force_n, 1),
                    }
                )
            else:
                seen["force_n"] = max(seen["force_n"], round(worst.force_n, 1))
        self._check_waiting_parts()

    def _ever_grasped(self, name: str) -> bool:
        return any(op.kind == "grasp" and op.part == name for op in self.script[: self.op_index + 1])

    def _retreat_targets(self) -> np.ndarray:
        """Joint targets backing the inserting tool ``RETREAT_M`` along its own -z (away from the part it let go)."""
        tcp = self.arms[INSERTER].tcp.pose
        q = self.arms[INSERTER].robot.get_qpos()
        targets = []
        for s in np.linspace(0.0, 1.0, 11)[1:]:
            back = Pose.create_from_pq(torch.tensor([[0.0, 0.0, -RETREAT_M * s]]))
            q_arm = self.inserter_driver.arm_ik_solve(tcp * back, q)
            q = torch.cat([q_arm, q[:, 7:]], dim=1)
            targets.append(q_arm[0].cpu().numpy())
        return np.stack(targets)

    def _check_assembled(self) -> None:
        """After the retreat: every part against its assembled pose relative to the first part (carried-over error)."""
        first = self.plan.first_part
        assembled = {name: m @ self.frame_in_cad[name] for name, m in self.assembled_pose.items()}
        ref_now = pose_matrices(self.parts[first].pose.raw_pose.double())[0].numpy()
        self.final_errors = {}
        for name, actor in self.parts.items():
            now = pose_matrices(actor.pose.raw_pose.double())[0].numpy()
            want = ref_now @ np.linalg.inv(assembled[first]) @ assembled[name]
            rel = np.linalg.inv(want) @ now
            angle = np.degrees(rotation_angle(rel))
            self.final_errors[name] = {
                "position_mm": float(np.linalg.norm(rel[:3, 3]) * 1e3),
                "angle_deg": float(angle),
            }

    # ------------------------------------------------------------------ the insertion interface (InsertionTask)
    @property
    def held_part(self):
        """The part being inserted (or the next one): its frame is its joint frame, as in ``AssemblyStep-v1``."""
        return self.moving

    def _insertion_tool(self):
        return self.arms[INSERTER].tcp

    # ------------------------------------------------------------------ evaluation, observations, rewards
    def evaluate(self) -> dict:
        current = self.insertion.evaluate(self.moving.pose.raw_pose)
        done = sum(1 for r in self.step_results if r["success"])
        return dict(
            success=torch.tensor([self.whole_success]),
            fail=torch.tensor([self.failure is not None]),
            step=torch.tensor([self.current_step]),
            steps_done=torch.tensor([done]),
            inserting=torch.tensor([self.inserting]),
            depth=current["depth"],
            lateral=current["lateral"],
        )

    def _get_obs_extra(self, info: dict):
        return dict(
            tcp_pose=self.arms[INSERTER].tcp.pose.raw_pose,
            part_pose=self.observed_held_pose(),
            part_vel=self.held_part_velocity(),
            goal_pose=self.goal_pose,
            insertion_axis=self.insertion_axis,
            nominal_grasp=self.nominal_grasp,
            inserting=torch.tensor([[float(self.inserting)]]),
        )

    @property
    def whole_success(self) -> bool:
        """The script ran to its end with no failure and every step seated."""
        return self.finished and self.failure is None and all(r["success"] for r in self.step_results)

    def compute_sparse_reward(self, obs, action, info: dict):
        return info["success"].float()

    def report(self) -> dict:
        """The episode so far as JSON-ready data: per step ``success`` and ``reason``, the first failure, the whole
        assembly's success, its simulated time, the transit contacts the plan does not expect (``transit_collisions``:
        step, segment, the two bodies, the peak force; recorded under ``transit_contacts="record"``) and, after the
        retreat, each part's final error (mm, deg)."""
        return {
            "whole_success": self.whole_success,
            "steps": [dict(r) for r in self.step_results],
            "failure": dict(self.failure) if self.failure else None,
            "control_steps": self.control_steps,
            "sim_time_s": self.control_steps / CONTROL_FREQ,
            "transit_collisions": [dict(c) for c in self.transit_collisions],
            "final_errors": getattr(self, "final_errors", None) if self.finished else None,
        }


__all__ = ["FAILURE_REASONS", "AssemblyEnv"]
