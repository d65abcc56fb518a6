"""Assembly-v1: a whole planned multi-part assembly in one continuous two-arm rollout.

Two Pandas on the workcell's table, the printed fixtures as static bodies, every part resting in its fixture. The
plan's script (:mod:`~mani_assembly.envs.assembly.script`) is executed by physics and joint position control: the arms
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
from gymnasium import spaces
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.registration import register_env

from mani_assembly.envs.assembly.operations import (
    OPERATION_RUNS,
    OperationRun,
    final_errors,
    script_time_limit,
    set_insertion_instance,
)
from mani_assembly.envs.assembly.parts import PartModels, build_part_actors, lay_in_fixtures
from mani_assembly.envs.assembly.script import HOLDER, INSERTER, OPEN_FINGER_M, ROLES, Operation, compile_script
from mani_assembly.envs.assembly.transit import TransitWatch, label_bodies
from mani_assembly.envs.insertion.arms import ArmDriver, gripper_action
from mani_assembly.envs.insertion.core import ActionConfig, InsertionCore
from mani_assembly.envs.insertion.env import DEFAULT_ADMITTANCE
from mani_assembly.envs.insertion.interface import CoreViews
from mani_assembly.envs.insertion.sampling import NOISE, episode_rng, random_rotation, random_translation
from mani_assembly.frames import pose_matrix
from mani_assembly.plans import load_workcell_spec
from mani_assembly.plans.steps import resolve_step_plan
from mani_assembly.protocol import (
    ASSEMBLY_PRESET,
    DEFAULT_NOISE_MODE,
    POSE_NOISE,
    TRANSIT_CONTACT_MODES,
    TRANSIT_CONTACTS,
    check_noise_mode,
)
from mani_assembly.sim.attach import detach
from mani_assembly.sim.config import CONTROL_FREQ, SIM_FREQ, contact_sim_config
from mani_assembly.sim.fixtures import assembly_sim_config_kwargs, build_workcell, load_fixture_pieces, load_part_pieces

ASSEMBLY_VIEW_OFFSET_M = np.array([-0.3, -0.25, 0.18])  # the close-up render camera, from the assembly area's centre
FAILURE_REASONS = ("grasp_missed", "collision_in_transit", "insertion_stuck", "part_dropped", "timeout")


def _check_one_cpu_env(robot_uids, supported: list, kwargs: dict) -> None:
    """Assembly-v1 drives two Pandas (``supported``) by joint targets, one env per process on the CPU; ``kwargs``, the
    env's keyword arguments for BaseEnv, get the CPU backend and joint position control where they leave them out."""
    if tuple(robot_uids) not in [tuple(r) for r in supported]:
        raise ValueError(f"Assembly-v1: robot_uids {robot_uids!r} is not one of {supported}")
    if kwargs.get("num_envs", 1) != 1 or kwargs.get("sim_backend", "cpu") not in ("cpu", "physx_cpu", "auto"):
        raise ValueError("Assembly-v1 runs one env per process on the CPU (num_envs=1, sim_backend='cpu')")
    kwargs["sim_backend"] = "cpu"
    kwargs.setdefault("control_mode", "pd_joint_pos")
    if kwargs["control_mode"] != "pd_joint_pos":
        raise ValueError(f"Assembly-v1 drives both arms by joint targets; got control_mode={kwargs['control_mode']!r}")


@register_env("Assembly-v1", max_episode_steps=20000)
class AssemblyEnv(CoreViews, BaseEnv):
    """
    **Task Description:**
    A whole assembly of a plan (the six benchmark assemblies, or a user's plan) in one episode: two Pandas at the
    workcell's base poses (``tasks/workcell.json``: ``robot_uids[0]`` inserts, ``robot_uids[1]`` holds), the printed
    fixtures of ``tasks/<assembly>/fixtures/`` as static bodies (their exact convex pieces), every part resting in its
    fixture. The plan is run as a script of operations:

    - **motions** follow the plan's joint paths (``setup`` and each step's ``segments``), interpolated at 1.5 rad/s
      (0.375 rad/s for approaches and lifts) and held at each corner of a path until the arm is there, under joint
      position control; an arm that cannot reach its target (blocked by a collision) fails the episode with
      ``collision_in_transit``;
    - **grasps**: the fingers close on the part in its fixture; when both fingers touch it the grasp becomes rigid
      where the part really is in the hand (a locked D6 joint, as in the peg task; the fingers then ease off 3 mm, and
      gravity acts on the part and on the sub-assembly it joins unless ``carried_gravity=False``). Fingers that close
      without touching both sides fail the episode with ``grasp_missed``. The holding arm takes the first part and
      holds the growing sub-assembly; a part that is inserted is welded to the sub-assembly where it stands (grasps
      and welds: locks 100 times stiffer in rotation than the step tasks', ``operations.LOCK_ROT_STIFFNESS``). When
      the holding arm regrasps, its approach goes to the plan's grasp on the part where the part is, which the seated
      errors have moved from the plan (``regrasp_at_part``);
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
      (``env.inserting`` says when they count). The goal is where the held part says it is or, for a part that does not
      meet the held part, where the parts it meets (within 1.5 mm, assembled) say it is, the mean of their goals
      (``plans.steps.step_anchors``: the top beam between its two posts); it moves with the sub-assembly
      (``goal_moves``). An insertion succeeds when the part
      is seated: its joint frame within 0.3 mm of the full engaged depth, 2 mm of the axis and 10 deg of its
      assembled orientation; after ``insertion_horizon`` control steps without that it fails with
      ``insertion_stuck``;
    - then release, the next step, and at the end a 5 cm retreat of the inserting arm.

    Every second control step of a transit (the plan's moves and the retreat) the contacts are read: one the plan does
    not expect (:mod:`.contact_rules`: arm against arm, a link against a part it does not work
    on, a carried part against anything but its hand) above 10 N fails the episode with ``collision_in_transit``,
    naming both bodies and the force (or, with ``transit_contacts="record"``, is recorded in :meth:`report`);
    an arm that settles more than 0.05 rad short of a target fails it with that reason too. A part
    waiting in its fixture that is knocked more than 5 mm or 5 deg out of place fails it with ``part_dropped``.
    ``info``: ``success`` (the whole assembly), ``fail``, ``step`` (the current step), ``steps_done``, ``inserting``,
    ``depth``/``lateral`` of the current insertion; :meth:`report` gives the per-step outcomes and the first failure
    with its reason, as JSON-ready data. CPU, one env per process.

    **Randomizations:**
    - the pose error (every reset): for each step of the plan, a translation of norm uniform in [0,
      ``pose_noise_pos``] and a rotation of angle uniform in [0, ``pose_noise_rot_deg``], both in random directions,
      drawn from the seed's own stream and applied where ``noise_mode`` puts it (above);
    - nothing else is drawn: the workcell, the fixtures, the parts' rest poses in them, the arms' home pose and the
      plan's paths are the plan's at every reset (a seeded reset rebuilds the scene, so a seed gives the same
      rollout whatever ran before it). ``options["miss_grasp"]`` (a part's name) moves that part out of its fixture,
      to test ``grasp_missed``.

    **Success Conditions:**
    - ``success``: the script ran to its end (the retreat included) with no failure, and every step's insertion was
      seated within ``insertion_horizon`` control steps: at some control step, ``depth >= engaged - 0.3 mm``
      (:data:`mani_assembly.protocol.SEAT_TOLERANCE_M`), ``lateral <= 2 mm`` and the part within 10 deg of its
      assembled orientation, all measured on the joint frame against the step's goal, which moves with the
      sub-assembly (``follow_held``);
    - ``fail``: the first failure, one of :data:`FAILURE_REASONS`. Either ends the episode (``terminated``).

    **Sample video:** the beams, zero error, seed 0, the motion tracker inserting, both views, played at 4x
    (``mani-assembly demos videos``).

    .. raw:: html

        <video controls width="768" src="docs/videos/Assembly-v1.mp4"></video>
    """

    _sample_video_link = "docs/videos/Assembly-v1.mp4"  # relative to the repository root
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
        regrasp_at_part: bool = True,
        transit_contacts: str = TRANSIT_CONTACTS,
        carried_gravity: bool = True,
        **kwargs,
    ):
        """``assembly``: a shipped assembly, or ``plan``: a plan folder or plan.json; the insertion knobs are those
        of ``AssemblyStep-v1``, ``preset`` too (``"plan"``: sharp holes, ``"paper"``: 2 mm lead-ins);
        ``insertion_horizon``: control steps per insertion; ``follow_held``: the insertion's joint moves with the held
        part at every control step (False: it stays where it was at the start); ``wide_regrasp``: the holding arm
        opens each finger to at least ``protocol.REGRASP_OPEN_M`` when it regrasps (False: the plan's opening, which
        the sub-assembly's offset in the inserting hand can close); ``regrasp_at_part``: the holding arm's regrasp
        approach goes to the planned grasp on the part where the part is, and the arm then brings the sub-assembly
        back to its planned pose (False: the approach at the plan's joints, where the part was planned to be);
        ``noise_mode``, ``transit_contacts`` (``"fail"``, or ``"record"`` in :meth:`report` and go on) and
        ``carried_gravity`` (False: a part is weightless from its grasp on, as in the tables measured before
        2026-12-24): see the class docstring."""
        if transit_contacts not in TRANSIT_CONTACT_MODES:
            raise ValueError(f"transit_contacts {transit_contacts!r} is not one of: {', '.join(TRANSIT_CONTACT_MODES)}")
        self.transit_contacts = transit_contacts
        self.noise_mode = check_noise_mode(noise_mode, "Assembly-v1")
        self.plan = resolve_step_plan(assembly, plan, task_id="Assembly-v1")
        _check_one_cpu_env(robot_uids, self.SUPPORTED_ROBOTS, kwargs)
        self.workcell = load_workcell_spec(self.plan.workcell)
        self.fixture_pieces = load_fixture_pieces(self.plan)
        self.preset = preset
        self.part_pieces, self.collision_meta = load_part_pieces(self.plan, preset)
        self.assembled_pose = {p.name: pose_matrix(p.assembled_pose) for p in self.plan.parts}  # CAD frames, assembled
        self.part_models = PartModels.load(self.plan, self.part_pieces, preset)
        self.script = compile_script(self.plan)
        self.pose_noise_pos = float(pose_noise_pos)
        self.pose_noise_rot = np.deg2rad(pose_noise_rot_deg)
        self.insertion_horizon = int(insertion_horizon)
        self.follow_held = bool(follow_held)
        self.wide_regrasp = bool(wide_regrasp)
        self.regrasp_at_part = bool(regrasp_at_part)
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
        # stacked: the parts stand where they seated, and a joint through several meets their offsets
        contact = assembly_sim_config_kwargs(self.collision_meta, stacked=True)
        return contact_sim_config(sim_freq=SIM_FREQ, control_freq=CONTROL_FREQ, **contact)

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
        self.holder_driver = ArmDriver(self.arms[HOLDER], "panda", self.device, False)
        self.insertion = InsertionCore(1, self.device, self._actions, CONTROL_FREQ, SIM_FREQ, self.noise_mode)

    def _load_scene(self, options: dict):
        ground, self.table, self.fixtures = build_workcell(self.scene, self.workcell, self.plan, self.fixture_pieces)
        self.parts = build_part_actors(self.scene, self.plan, self.part_models)
        finger_links = [[link for link in arm.robot.get_links() if "finger" in link.name] for arm in self.arms]
        self.finger_entities = [frozenset(link._objs[0].entity for link in links) for links in finger_links]
        self.robot_entities = [frozenset(link._objs[0].entity for link in arm.robot.get_links()) for arm in self.arms]
        self._bodies = label_bodies(ground, self.table, self.fixtures, self.parts, self.arms)

    # ------------------------------------------------------------------ episodes
    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        seed = int(self._episode_seed[0]) if self._episode_seed is not None else 0
        home = np.concatenate([self.workcell.home_q, [OPEN_FINGER_M, OPEN_FINGER_M]])
        for arm in self.arms:
            arm.robot.set_qpos(torch.as_tensor(home, dtype=torch.float32)[None])
            arm.robot.set_qvel(torch.zeros((1, 9)))
        miss_grasp = options.get("miss_grasp")
        self.rest_pq = lay_in_fixtures(self.parts, self.plan, self.workcell, self.part_models, miss_grasp)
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
        self.seated_errors = None
        self.q_target = [home[:7].copy(), home[:7].copy()]
        self.finger_target = [OPEN_FINGER_M, OPEN_FINGER_M]
        self.step_results = [
            {"step": s.index, "moving": s.moving, "success": None, "reason": None} for s in self.plan.steps
        ]
        self.failure: dict | None = None
        self.transit = TransitWatch(self, self._bodies, self.transit_contacts)
        self.finished = False
        self.control_steps = 0
        self.insertion_started = False
        self.current_step = 0
        self.op_index = 0
        set_insertion_instance(self, 0, nominal=True)
        self._start_operation(0)

    # ------------------------------------------------------------------ the script
    @property
    def operation(self) -> Operation | None:
        return self.script[self.op_index] if self.op_index < len(self.script) else None

    @property
    def goal_moves(self) -> bool:
        """Whether the insertion's goal moves during an insertion (with the sub-assembly: ``follow_held``)."""
        return self.follow_held

    @property
    def inserting(self) -> bool:
        """Whether the next ``step`` applies its action (an insertion is running)."""
        op = self.operation
        return op is not None and op.kind == "insert" and self.failure is None

    def _start_operation(self, index: int) -> None:
        """Make operation ``index`` of the script the running one (past the end: the script is finished)."""
        self.op_index = index
        op = self.operation
        self.running: OperationRun | None = None
        if op is None:
            self.finished = True
            return
        if op.step >= 0:
            self.current_step = op.step
        self.insertion_started = False
        self.running = OPERATION_RUNS[op.kind](self, op)
        self.running.start()

    def advance(self) -> None:
        """The running operation is done: start the next one."""
        self._start_operation(self.op_index + 1)

    def fail(self, reason: str, detail: str) -> None:
        """End the episode: the first failure, with its reason (one of ``FAILURE_REASONS``), in the current step."""
        step = self.current_step
        self.failure = {"step": step, "reason": reason, "detail": detail}
        if self.step_results[step]["success"] is None:
            self.step_results[step].update(success=False, reason=reason)
        if reason == "insertion_stuck":  # where the seated parts stand: a joint through several meets them there
            self.seated_errors = {n: e for n, e in final_errors(self).items() if n in self.welds}

    # ------------------------------------------------------------------ actions
    def _step_action(self, action):
        if self.running is not None and self.failure is None:
            self.running.command(action)
        actions = {}
        for i in range(len(self.arms)):
            gripper = gripper_action(torch.tensor([[self.finger_target[i]]], dtype=torch.float64))
            arm_q = torch.as_tensor(self.q_target[i], dtype=torch.float64)[None]
            actions[f"panda-{i}"] = torch.cat([arm_q, gripper], dim=1).float()
        return super()._step_action(actions)

    def _after_control_step(self):
        self.control_steps += 1
        self.insertion_started = False
        if self.running is None or self.failure is not None:
            return
        self.running.steps += 1
        self.running.after_control_step()
        if self.failure is None and self.control_steps >= self.time_limit:
            self.fail("timeout", f"{self.control_steps} control steps")

    def arm_q(self, arm: int) -> np.ndarray:
        """Arm ``arm``'s seven joint positions now."""
        return self.arms[arm].robot.get_qpos()[0, :7].cpu().numpy()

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
        retreat, each part's final error (mm, deg); after an insertion that stalls, each seated part's error then
        (``seated_errors``: against its assembled pose relative to the first part)."""
        return {
            "whole_success": self.whole_success,
            "steps": [dict(r) for r in self.step_results],
            "failure": dict(self.failure) if self.failure else None,
            "control_steps": self.control_steps,
            "sim_time_s": self.control_steps / CONTROL_FREQ,
            "transit_collisions": [dict(c) for c in self.transit.collisions],
            "final_errors": getattr(self, "final_errors", None) if self.finished else None,
            "seated_errors": self.seated_errors,
        }


__all__ = ["FAILURE_REASONS", "AssemblyEnv"]
