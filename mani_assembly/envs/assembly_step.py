"""AssemblyStep-v1: one insertion step of a planned multi-part assembly, the assembled parts held fixed.

The scene is read from a plan (``tasks/<assembly>/plan.json`` or a user's plan folder) through the plan reader and
from its collision pieces; nothing is planned at run time. The insertion itself is the shared insertion core of
:mod:`mani_assembly.envs.insertion`, exactly as for ``FMBPegInsert-v1``, so policies trained on the pegs run here
unchanged (Table 2 of the paper: zero-shot transfer).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import sapien
import torch
from mani_skill import logger
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.building.ground import build_ground
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose
from scipy.spatial.transform import Rotation

from mani_assembly.envs.insertion.arms import ObstacleBox
from mani_assembly.envs.insertion.env import DEFAULT_ADMITTANCE, InsertionEnv
from mani_assembly.envs.insertion.sampling import (
    GRASP,
    PLACEMENT,
    episode_rng,
    quat_from_matrix,
    random_rotation,
    tilted_placement,
)
from mani_assembly.frames import matrix_pose, pose_matrix
from mani_assembly.geometry import load_pieces
from mani_assembly.geometry.joints import convex_manager, pieces_collide
from mani_assembly.geometry.verify import _fcl_convex
from mani_assembly.plans.steps import collision_path, resolve_step_plan, step_scene
from mani_assembly.protocol import ASSEMBLY_PRESET, ENV_HORIZON_LIMITS, SEAT_TOLERANCE_M, STEP_SUCCESS_MODES
from mani_assembly.sim.actors import build_pieces_actor
from mani_assembly.sim.config import contact_sim_config
from mani_assembly.sim.fixtures import assembly_sim_config_kwargs

SUCCESS_DEPTH = 0.01  # m: the paper's 1 cm of insertion, or the joint's engaged length less 1 mm if shorter
SUCCESS_DEPTH_MARGIN = 0.001
SUCCESS_LATERAL = 0.002  # m off the insertion axis: inside the joint, not beside it
SUCCESS_ANGLE_DEG = 10.0
REACH_WAYPOINTS = 6
MAX_PLACEMENT_DRAWS = 50
MAX_GRASP_DRAWS = 20
HAND_CHECKS = 16  # poses along the path at which the hand is screened
HAND_MARGIN = 0.002  # m the hand's boxes are grown by for the screen
PART_COLORS = [(0.85, 0.45, 0.15), (0.25, 0.45, 0.75), (0.35, 0.65, 0.35), (0.75, 0.7, 0.3), (0.6, 0.4, 0.7)]
# The Panda hand as boxes in the tool frame (z: palm to fingertips, y: the fingers' closing axis), metres:
# (centre, half extents). The palm ends 38 mm behind the TCP; each finger is 20 x 20 x 54 mm.
PALM_BOX = (np.array([0.0, 0.0, -0.07]), np.array([0.03, 0.1, 0.032]))
FINGER_HALF = np.array([0.01, 0.01, 0.027])
FINGER_Z = -0.018


def _box_piece(centre: np.ndarray, half: np.ndarray) -> np.ndarray:
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    return centre + corners * half


def hand_pieces(finger_opening: float, margin: float = HAND_MARGIN) -> list[np.ndarray]:
    """The Panda hand's palm and fingers as convex boxes in the tool frame, fingers ``finger_opening`` (m) apart,
    grown by ``margin`` on every side (the fingers' inner faces stay on the part)."""
    y = 0.5 * finger_opening + FINGER_HALF[1] + 0.5 * margin
    finger = FINGER_HALF + np.array([margin, 0.5 * margin, margin])
    return [
        _box_piece(PALM_BOX[0], PALM_BOX[1] + margin),
        _box_piece(np.array([0.0, y, FINGER_Z]), finger),
        _box_piece(np.array([0.0, -y, FINGER_Z]), finger),
    ]


@register_env("AssemblyStep-v1", max_episode_steps=ENV_HORIZON_LIMITS["AssemblyStep-v1"])
class AssemblyStepEnv(InsertionEnv):
    """
    **Task Description:**
    One insertion step of a planned multi-part assembly (the six benchmark assemblies, or a user's plan). The parts
    already assembled at that step stand in their assembled poses, fixed (kinematic: the holding arm comes with
    ``Assembly-v1``); a robot holds the moving part by the planned grasp and must insert it along the planned
    insertion path. The grasp is rigid as in ``FMBPegInsert-v1`` (a locked D6 joint; the part does not collide with
    the robot holding it), the controller knows only the nominal grasp, and actions are object delta poses in the
    world frame through the same admittance layer. Collision comes from the shipped exact convex pieces
    (``assets/<assembly>/collision.json``; with ``preset="paper"``, ``collision_ch2000um.json``: the same parts with
    a 2 mm x 45 deg lead-in at the opening of every joint's hole, as the FMB ``paper`` board has).

    The held part's frame (``held_part.pose``) is its **joint frame**, not its mesh origin: z points against the
    insertion direction, the origin is the centre of the part's leading feature (the vertices within 1 mm of its most
    advanced point along the insertion direction: a peg's tip face, the tips of every peg of a multi-peg part), so
    that rotation actions turn the part about the point where it meets the joint, as for a peg. At the goal it
    coincides with the step's goal frame; the x axis is fixed by the insertion direction alone.

    **Randomizations:**
    - the step (``step="all"``): uniform over the plan's steps at each reconfiguration (``reconfiguration_freq=1``
      by default for ``"all"``); a fixed ``step=k`` never changes;
    - the assembly pose (every reset): the step's goal frame is placed like the FMB board: position uniform in
      ``position_low/high`` (m), insertion axis tilted from vertical by ``tilt_deg`` (default 0-90 deg, so side
      insertions occur) towards an azimuth uniform in ``azimuth_deg``, rotation about it uniform in +-``roll_deg``;
      the whole assembly moves rigidly with it. For arms on the CPU the pose is redrawn until the arm can follow the
      path (IK chained along it, within 1 mm / 1 deg, inside the joint limits, its skeleton clear of the ground and of
      the assembled parts' boxes); ``options["assembly_pose"]`` sets the pose of the plan's world frame instead;
    - the nominal grasp (every reset): the planned grasp rotated about the tool point by an angle uniform in
      [0, ``grasp_angle_deg``] (30 deg) about a random axis, redrawn (up to 20 times, then the plan's own grasp) until
      the hand (palm and finger boxes) is clear (by 2 mm) of the assembled parts at 16 poses along the path;
    - the in-hand error (every reset): as in ``FMBPegInsert-v1``, up to ``pose_noise_pos`` (4 mm) and
      ``pose_noise_rot_deg`` (4 deg);
    - the pre-insertion distance (every reset): uniform in ``pre_insertion_range`` (default 10-20 mm, inside the 20 mm
      approach the planner checked) before the joint's entry; the start on the path as in ``FMBPegInsert-v1``
      (``reset_mode="guided"``).
    A reset without a seed draws a new instance, reproducibly from the first seed.

    **Success Conditions:**
    - ``depth >= min(10 mm, engaged - 1 mm)``: the joint frame's origin has travelled that far past the joint's entry
      along the insertion axis, where ``engaged`` is how far the part travels inside its joint (measured on the
      pieces: backing out, the distance at which the part first stands 1 mm clear of every assembled part);
      with ``success="seat"``, ``depth >= engaged - 0.3 mm`` instead (:data:`mani_assembly.protocol.SEAT_TOLERANCE_M`:
      the part seated, as ``Assembly-v1``'s insertions ask);
    - ``lateral <= 2 mm`` off the insertion axis (inside the joint, not beside it);
    - the part's orientation within 10 deg of its assembled orientation.
    The part is rigid, so a multi-peg step (the gamepad's shell) succeeds only with every peg in its hole.

    **Rewards:** as ``FMBPegInsert-v1`` (``sparse`` default, ``dense``, ``normalized_dense``).

    **Sample video:** the beams' step 1 (the left post into the base beam), the Panda, zero error, seed 0, the motion
    tracker (``mani-assembly demos videos``).

    .. raw:: html

        <video controls width="512" src="docs/videos/AssemblyStep-v1.mp4"></video>
    """

    _sample_video_link = "docs/videos/AssemblyStep-v1.mp4"  # relative to the repository root
    TASK_ID = "AssemblyStep-v1"

    def __init__(
        self,
        *args,
        assembly: str | None = None,
        plan: str | Path | None = None,
        step: int | str = 0,
        preset: str = ASSEMBLY_PRESET,
        robot_uids: str = "floating_panda_gripper",
        success: str = "1cm",
        pre_insertion_range: tuple[float, float] = (0.01, 0.02),
        position_low: tuple[float, float, float] = (0.45, -0.15, 0.15),
        position_high: tuple[float, float, float] = (0.60, 0.15, 0.30),
        tilt_deg: tuple[float, float] = (0.0, 90.0),
        azimuth_deg: tuple[float, float] = (-45.0, 45.0),
        roll_deg: float = 45.0,
        admittance=DEFAULT_ADMITTANCE,
        reconfiguration_freq: int | None = None,
        **kwargs,
    ):
        """``assembly``: a shipped assembly (beams, stool, plumber_block, gamepad, toy_car, drone), or ``plan``: a
        plan folder or plan.json (bring-your-own CAD); ``step``: a step index or ``"all"``; ``preset``: the joint
        geometry, one of :data:`mani_assembly.cad.assemblies.ASSEMBLY_PRESETS`; ``success``: ``"1cm"`` (Table 2's
        protocol) or ``"seat"`` (the full depth, as a whole-assembly rollout asks). The insertion knobs are those of
        :class:`InsertionEnv`."""
        if success not in STEP_SUCCESS_MODES:
            raise ValueError(f"success {success!r} is not one of: {', '.join(STEP_SUCCESS_MODES)}")
        self.success_mode = success
        self.plan = resolve_step_plan(assembly, plan)
        n_steps = len(self.plan.steps)
        if step != "all" and (
            isinstance(step, bool) or not isinstance(step, int | np.integer) or not 0 <= step < n_steps
        ):
            raise ValueError(
                f"step {step!r} is not a step of {self.plan.name!r}: one of 0..{n_steps - 1} or 'all' "
                f"({', '.join(f'{s.index}: {s.moving}' for s in self.plan.steps)})"
            )
        self.step_choice = step
        self.preset = preset
        self.collision_meta = load_pieces(collision_path(self.plan, preset))[1]
        self.position_low = np.asarray(position_low, dtype=np.float64)
        self.position_high = np.asarray(position_high, dtype=np.float64)
        self.tilt = np.deg2rad(tilt_deg)
        self.azimuth = np.deg2rad(azimuth_deg)
        self.roll = np.deg2rad(roll_deg)
        if reconfiguration_freq is None:
            reconfiguration_freq = 1 if step == "all" else 0
        super().__init__(
            *args,
            robot_uids=robot_uids,
            pre_insertion_range=pre_insertion_range,
            admittance=admittance,
            reconfiguration_freq=reconfiguration_freq,
            **kwargs,
        )

    @property
    def _default_sim_config(self):
        """The peg task's settings, except the contact offset and PCM (measured on the gamepad's shell and the
        drone's propellers, docs/physics.md): a rim passing a rim at the clearance gets a ghost contact whenever the
        pair's contact distance (twice the offset) exceeds the gap, so the offset stays below half the clearance; and
        PCM off, as the clearance probe found right for exact prisms (PCM on for CoACD hulls, which can miss
        contact without it)."""
        # a plan's own pieces say whether PCM is wanted and their clearance (the rule: sim.fixtures, one place)
        return contact_sim_config(
            sim_freq=self._sim_freq,
            control_freq=self._control_freq,
            **assembly_sim_config_kwargs(self.collision_meta),
        )

    @property
    def _default_human_render_camera_configs(self):
        pose = sapien_utils.look_at(eye=[0.95, -0.45, 0.55], target=[0.5, 0.0, 0.25])
        return CameraConfig("render_camera", pose=pose, width=512, height=384, fov=0.8, near=0.01, far=10)

    # ------------------------------------------------------------------ loading
    def _load_scene(self, options: dict):
        build_ground(self.scene, floor_width=4, altitude=0.0)
        if self.step_choice == "all":
            rng = np.random.default_rng(int(self._episode_seed[0]) if self._episode_seed is not None else 0)
            index = int(rng.integers(0, len(self.plan.steps)))
        else:
            index = int(self.step_choice)
        self.step_index = index
        self.step_spec = step_scene(str(self.plan.path), index, self.preset)
        far = sapien.Pose(p=[0.0, 0.0, -1.0])
        self.fixed_parts = {}
        self._fixed_origin = {}  # each assembled part's actor frame in the plan world: at its pieces' centre
        for k, name in enumerate(self.step_spec.assembled):
            pieces = self.step_spec.fixed_pieces[name]
            centre = 0.5 * (
                np.min([p.min(axis=0) for p in pieces], axis=0) + np.max([p.max(axis=0) for p in pieces], axis=0)
            )
            origin = np.eye(4)
            origin[:3, 3] = centre
            self._fixed_origin[name] = origin
            self.fixed_parts[name] = build_pieces_actor(
                self.scene,
                f"fixed_{name}",
                [p - centre for p in pieces],
                body_type="kinematic",
                color=PART_COLORS[(k + 1) % len(PART_COLORS)],
                initial_pose=far,
            )
        self.held_part = build_pieces_actor(
            self.scene,
            f"part_{self.step_spec.moving}",
            list(self.step_spec.part_pieces),
            density=1000.0,
            color=PART_COLORS[0],
            initial_pose=far,
        )
        self._attach_held_part()
        self._set_collision_filters([self.held_part])
        engaged = self.step_spec.engaged_m
        if self.success_mode == "seat":
            self.insertion.success_depth[:] = max(1e-4, engaged - SEAT_TOLERANCE_M)
        else:
            self.insertion.success_depth[:] = max(1e-4, min(SUCCESS_DEPTH, engaged - SUCCESS_DEPTH_MARGIN))
        self.insertion.success_lateral[:] = SUCCESS_LATERAL
        self.insertion.success_angle[:] = np.deg2rad(SUCCESS_ANGLE_DEG)
        self._finger_half = torch.full((self.num_envs,), 0.5 * self.step_spec.finger_opening_m, device=self.device)
        self.assembly_pose = torch.zeros((self.num_envs, 7), device=self.device)
        self._fixed_manager = None  # FCL broad phase of the assembled parts, for the hand screen (built on first use)
        self._part_boxes = []  # (centre, half extents) of each assembled part in the plan world, for the reach screen
        for name in self.step_spec.assembled:
            pts = np.concatenate(self.step_spec.fixed_pieces[name])
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            box = (0.5 * (lo + hi), 0.5 * (hi - lo))
            self._part_boxes.append(tuple(torch.as_tensor(v, dtype=torch.float32, device=self.device) for v in box))

    def finger_half_width(self) -> torch.Tensor:
        return self._finger_half

    # ------------------------------------------------------------------ episodes
    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        seeds = [int(self._episode_seed[int(i)]) for i in env_idx.tolist()]
        draws = self.draw_grasp_noise_and_path(seeds, options)
        grasps = np.stack([self._clear_grasp(s) for s in seeds])
        start_qpos = None
        given = options.get("assembly_pose")
        if given is not None:
            world = np.broadcast_to(np.asarray(given, dtype=np.float64).reshape(-1, 7), (b, 7)).copy()
            world[:, 3:] /= np.linalg.norm(world[:, 3:], axis=1, keepdims=True)
            goals = np.stack([pose_matrix(w) @ self.step_spec.goal for w in world])
        else:
            picks = [self._sample_reachable_goal(s, g, p) for s, g, p in zip(seeds, grasps, draws["pre"])]
            goals = np.stack([p[0] for p in picks])
            start_qpos = picks[0][1] if b == 1 else None
        placement = [g @ np.linalg.inv(self.step_spec.goal) for g in goals]  # plan world -> our world
        self.assembly_pose[env_idx] = torch.as_tensor(
            np.stack([matrix_pose(m) for m in placement]), dtype=torch.float32
        )
        for name, actor in self.fixed_parts.items():
            poses = np.stack([matrix_pose(m @ self._fixed_origin[name]) for m in placement])
            actor.set_pose(Pose.create(torch.as_tensor(poses, dtype=torch.float32, device=self.device)))
        goal7 = np.stack([matrix_pose(g) for g in goals])
        axis = -goals[:, :3, 2]

        def replan():
            qpos, why = self._plan_arm_path(goals[0], grasps[0], float(draws["pre"][0]))
            if qpos is None:
                logger.warning(f"AssemblyStep-v1: the {self.robot_uids} cannot follow the path ({why})")
            return qpos

        self.set_task_instance(
            env_idx,
            goal7,
            axis,
            np.full(b, self.step_spec.engaged_m),
            grasps,
            draws,
            self._finger_half[env_idx],
            start_qpos=start_qpos,
            replan=replan,
        )

    def _clear_grasp(self, seed: int) -> np.ndarray:
        """The planned grasp turned about the tool point by draws of the grasp stream (the first is the one every
        insertion task draws) until the hand stays clear of the assembled parts at the start and at the goal; after
        ``MAX_GRASP_DRAWS`` misses, the planned grasp itself (the planner checked it)."""
        planned = self.step_spec.tcp_in_part
        rng = episode_rng(seed, GRASP)
        for _ in range(MAX_GRASP_DRAWS):
            grasp = planned.copy()
            grasp[:3, :3] = Rotation.from_rotvec(random_rotation(rng, self.grasp_angle)).as_matrix() @ planned[:3, :3]
            if self._hand_clear(grasp):
                return matrix_pose(grasp)
        return matrix_pose(planned)

    def _hand_clear(self, tcp_in_part: np.ndarray) -> bool:
        """Palm and finger boxes apart from every assembled part, with the part at ``HAND_CHECKS`` poses along its
        path, from the goal to 20 mm before the joint's entry."""
        if self._fixed_manager is None:
            fixed = [p for n in self.step_spec.assembled for p in self.step_spec.fixed_pieces[n]]
            self._fixed_manager = convex_manager(fixed)
            self._hand_objects = [_fcl_convex(p) for p in hand_pieces(self.step_spec.finger_opening_m)]
        for back in np.linspace(0.0, self.step_spec.engaged_m + 0.02, HAND_CHECKS):
            part = self.step_spec.goal.copy()
            part[:3, 3] += part[:3, 2] * back
            if pieces_collide(self._hand_objects, part @ tcp_in_part, self._fixed_manager):
                return False
        return True

    def _sample_goal(self, rng: np.random.Generator) -> np.ndarray:
        pose = tilted_placement(rng, self.position_low, self.position_high, self.tilt, self.azimuth, self.roll)
        return pose_matrix(pose)

    def _sample_reachable_goal(
        self, seed: int, grasp: np.ndarray, pre: float
    ) -> tuple[np.ndarray, torch.Tensor | None]:
        """Draw goal-frame placements until the arm can follow the path (``ArmDriver.redraw_until_reachable``)."""
        rng = episode_rng(seed, PLACEMENT)
        return self.arm.redraw_until_reachable(
            lambda: self._sample_goal(rng),
            lambda goal: self._plan_arm_path(goal, grasp, pre),
            MAX_PLACEMENT_DRAWS,
            self.num_envs != 1,
            f"AssemblyStep-v1: no reachable placement of {self.plan.name} step {self.step_index} (seed {seed}); "
            "narrow position_low/high or tilt_deg",
        )

    def _plan_arm_path(self, goal: np.ndarray, grasp: np.ndarray, pre: float) -> tuple[torch.Tensor | None, str]:
        """Can the arm track the straight path from ``pre`` before the entry to the goal? (``plan_path``)"""
        f32 = dict(dtype=torch.float32, device=self.device)
        tcp_in_part = Pose.create(torch.as_tensor(grasp, **f32)[None])
        goal_q = torch.as_tensor(quat_from_matrix(goal[:3, :3]), **f32)[None]
        up = goal[:3, 2]
        offsets = np.linspace(self.step_spec.engaged_m + float(pre), 0.0, REACH_WAYPOINTS)
        tcps = [
            Pose.create_from_pq(torch.as_tensor(goal[:3, 3] + up * o, **f32)[None], goal_q) * tcp_in_part
            for o in offsets
        ]
        pose = torch.as_tensor(matrix_pose(goal @ np.linalg.inv(self.step_spec.goal)), **f32)[None]
        boxes = [ObstacleBox("assembly", pose, *box) for box in self._part_boxes]
        return self.arm.plan_path(tcps, boxes)

    # ------------------------------------------------------------------ reset info
    def reset(self, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        info.update(
            assembly=self.plan.name,
            step=self.step_index,
            moving=self.step_spec.moving,
            assembly_pose=self.assembly_pose.clone(),
            engaged_length=self.step_spec.engaged_m,
        )
        return obs, info


__all__ = ["AssemblyStepEnv", "hand_pieces"]
