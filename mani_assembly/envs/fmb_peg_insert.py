"""FMBPegInsert-v1: insert one of the 8 FMB pegs, held by a robot, into its board placed anywhere in SE(3)."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
import sapien
import torch
from gymnasium import spaces
from mani_skill import logger
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.building.ground import build_ground
from mani_skill.utils.geometry.rotation_conversions import (
    axis_angle_to_quaternion,
    matrix_to_euler_angles,
    matrix_to_quaternion,
    quaternion_apply,
    quaternion_invert,
    quaternion_multiply,
    quaternion_to_axis_angle,
    quaternion_to_matrix,
)
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.pose import Pose

import mani_assembly.agents  # noqa: F401  (registers the xarm7 agent)
from mani_assembly.cad import DEFAULT_CLEARANCE_M, fmb
from mani_assembly.cad.fmb import PEG_NAMES
from mani_assembly.cad.fmb_assets import load_fmb_asset
from mani_assembly.control.admittance import (
    AdmittanceConfig,
    admittance_step,
    apply_admittance_offset,
    check_admittance_stability,
    reset_admittance_state,
    zero_admittance_state,
)
from mani_assembly.control.ik import ArmIK
from mani_assembly.frames import pose_matrices
from mani_assembly.sim.actors import build_pieces_actor
from mani_assembly.sim.config import CONTROL_FREQ, SIM_FREQ, contact_sim_config
from mani_assembly.sim.contacts import contact_wrench

DEFAULT_ADMITTANCE = AdmittanceConfig()  # the paper's compliance layer is on unless admittance=None
SUCCESS_DEPTH = 0.01  # m: the paper's "initial alignment", the peg tip 1 cm inside the hole
SUCCESS_LATERAL = 0.005  # m: the tip must be inside the hole's footprint, not beside the board
PATH_WAYPOINTS = 16
ARM_GROUND_CLEARANCE = 0.05  # m, the arm's skeleton (segments between link origins) above the ground
ARM_BOARD_CLEARANCE = 0.07  # m, the arm's skeleton from the board's box (Panda links are ~6 cm in radius)
BOARD_HALF_EXTENT = torch.tensor([0.5 * fmb.BOARD_SIZE, 0.5 * fmb.BOARD_SIZE, 0.5 * fmb.BOARD_THICKNESS]) * 1e-3
JOINT_LIMIT_MARGIN = 0.05  # rad
IK_LIMIT_RETRIES = 4  # re-solves of an IK solution clamped back inside the joint limits
REACH_WAYPOINTS = 6  # path poses, start to goal, that IK must reach chained as the controller does
MAX_BOARD_DRAWS = 50  # redraws of the board pose (its own random stream) until an arm can follow the path
GRASP_ROT_STIFFNESS = 1e4  # N m / rad
GRASP_ROT_DAMPING = 10.0  # N m s / rad
# Collision filtering: the held peg collides with the board (and ground) but not with the robot holding it.
_PEG_GROUP = 1 << 1
_ROBOT_GROUP = 1 << 0


@lru_cache(maxsize=4)
def _arm_ik(urdf_path: str, ee_link: str, joints: tuple[str, ...]) -> ArmIK:
    return ArmIK(urdf_path, ee_link, list(joints))


def _rng(seed: int, stream: int) -> np.random.Generator:
    """Independent random streams per episode: board pose (0), grasp (1), in-hand noise (2), path (3), start (4)."""
    return np.random.default_rng([int(seed), stream])


def _random_rotation(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    """Axis uniform on the sphere, angle uniform in [0, max_angle]: an axis-angle vector (rad)."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return axis * rng.uniform(0.0, max_angle)


def _random_translation(rng: np.random.Generator, max_norm: float) -> np.ndarray:
    """Direction uniform on the sphere, norm uniform in [0, max_norm] (m)."""
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    return direction * rng.uniform(0.0, max_norm)


def _quat_from_matrix_np(m: np.ndarray) -> np.ndarray:
    return matrix_to_quaternion(torch.as_tensor(m, dtype=torch.float64)).numpy()


def _quat_from_axis_angle_np(v: np.ndarray) -> np.ndarray:
    return axis_angle_to_quaternion(torch.as_tensor(v, dtype=torch.float64)).numpy()


def _look_rotation(z_axis: np.ndarray, roll: float) -> np.ndarray:
    """A rotation matrix whose z axis is ``z_axis``, turned by ``roll`` about it (x from a fixed helper axis)."""
    z = z_axis / np.linalg.norm(z_axis)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    base = np.column_stack([x, y, z])
    c, s = np.cos(roll), np.sin(roll)
    return base @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@register_env("FMBPegInsert-v1", max_episode_steps=100)
class FMBPegInsertEnv(BaseEnv):
    """
    **Task Description:**
    A robot holds one of the 8 FMB pegs (rectangle, round, oval, hexagon, arch, square_circle, double_square,
    three_prong) and must insert it into the matching blind hole of a board whose pose is randomized in SE(3), so the
    insertion direction ranges from top-down to sideways. The grasp is rigid (a locked PhysX D6 joint between the
    tool frame and the peg; the peg does not collide with the robot holding it). The controller knows only the
    *nominal* grasp; the true in-hand pose of the peg differs from it by a random error. Actions are delta poses of
    the **object** in the world frame, turned into an end-effector target through the nominal grasp. By default
    (``admittance=AdmittanceConfig()``) actions move a commanded object pose (kept within ``command_lead`` of the
    believed one) and the PhysX contact wrench on the part offsets the tool target through the mass-spring-damper
    law of :mod:`mani_assembly.control.admittance`; ``admittance=None`` makes the deltas relative to the believed
    pose with no compliance layer.

    **Randomizations:**
    - the peg (``peg="all"``): uniform over the 8 pegs at each reconfiguration (CPU, ``reconfiguration_freq=1`` by
      default; on the GPU one peg per parallel sub-scene, untested: see README, GPU: not yet);
    - the board pose (every reset): position uniform in ``board_position_low/high`` (m, robot base frame); hole axis
      tilted from vertical by ``board_tilt_deg`` (uniform, default 0-90 deg) towards an azimuth uniform in
      ``board_azimuth_deg`` (default -45..45 deg about +x, so side insertions push away from the robot); rotation
      about the hole axis uniform in +-``board_roll_deg`` (default 45 deg). For arms on the CPU the pose is redrawn
      from the board's stream until the arm can follow the whole path: IK chained along it from the start, as the
      ``pd_ee_pose`` controller does, within 1 mm / 1 deg, 0.05 rad inside the joint limits, the arm clear of ground
      and board; if none of 50 draws is, reset raises ``RuntimeError``. ``options["board_pose"]`` sets it (an
      unreachable explicit pose is used as given, with a warning);
    - the nominal grasp (every reset): rotated about the grasp point by an angle uniform in [0, ``grasp_angle_deg``]
      (default 30 deg) about a uniformly random axis, from a top-down grasp 15 mm below the peg's top;
    - the in-hand error (every reset): a translation of norm uniform in [0, ``pose_noise_pos``] (default 4 mm) and a
      rotation of angle uniform in [0, ``pose_noise_rot_deg``] (default 4 deg), both in random directions;
    - the pre-insertion distance (every reset): tip uniform in ``pre_insertion_range`` (default 5-10 cm) above the hole
      opening along its axis. The planned path is the straight line from there to the inserted pose;
    - the start on the path (every reset, ``reset_mode="guided"`` only): tip height uniform in
      ``[guided_lower_bound * pre, pre]`` above the opening, ``options["guided_lower_bound"]`` overriding the knob
      (the reverse curriculum of ``mani_assembly.curriculum``); ``reset_mode="nominal"`` always starts at ``pre``.
    The board pose is drawn from its own random stream: the same seed gives the same grasp, error and path wherever
    the board stands.

    **Success Conditions:**
    - the peg tip is at least 10 mm inside the hole along its axis (``depth >= 0.01``) and within 5 mm of the hole
      axis (``lateral <= 0.005``), both measured in the board frame from the true peg pose.

    **Rewards:** ``sparse`` (default, the paper's): 1 on success, and success terminates. ``dense``: 10 on success
    plus potential-based shaping (:meth:`compute_dense_reward`); ``normalized_dense`` divides it by 10.
    """

    SUPPORTED_ROBOTS = ["panda", "floating_panda_gripper", "xarm7"]
    SUPPORTED_REWARD_MODES = ("sparse", "dense", "normalized_dense", "none")
    agent: Any

    def __init__(
        self,
        *args,
        peg: str = "all",
        robot_uids: str = "panda",
        clearance: float = DEFAULT_CLEARANCE_M,
        grasp_angle_deg: float = 30.0,
        pose_noise_pos: float = 0.004,
        pose_noise_rot_deg: float = 4.0,
        pre_insertion_range: tuple[float, float] = (0.05, 0.10),
        board_position_low: tuple[float, float, float] = (0.45, -0.15, 0.15),
        board_position_high: tuple[float, float, float] = (0.60, 0.15, 0.30),
        board_tilt_deg: tuple[float, float] = (0.0, 90.0),
        board_azimuth_deg: tuple[float, float] = (-45.0, 45.0),
        board_roll_deg: float = 45.0,
        action_pos_scale: float = 0.01,
        action_rot_scale: float = 0.1,
        reset_mode: str = "nominal",
        guided_lower_bound: float = 0.0,
        admittance: AdmittanceConfig | None = DEFAULT_ADMITTANCE,
        command_lead: float = 0.01,
        sim_freq: int = SIM_FREQ,
        control_freq: int = CONTROL_FREQ,
        reconfiguration_freq: int | None = None,
        **kwargs,
    ):
        if peg != "all" and peg not in PEG_NAMES:
            raise ValueError(f"peg {peg!r} is not one of: {', '.join(PEG_NAMES)}, or 'all'")
        if robot_uids not in self.SUPPORTED_ROBOTS:
            raise ValueError(f"robot_uids {robot_uids!r} is not one of: {', '.join(self.SUPPORTED_ROBOTS)}")
        if clearance <= 0:
            raise ValueError(f"clearance must be positive (metres per side), got {clearance}")
        if reset_mode not in ("nominal", "guided"):
            raise ValueError(f"reset_mode {reset_mode!r} is not one of: nominal, guided")
        self.reset_mode = reset_mode
        self.admittance = admittance if admittance is None or admittance.enabled else None
        self.command_lead = float(command_lead)
        if self.admittance is not None:
            check_admittance_stability(self.admittance, 1.0 / control_freq)
        self.guided_lower_bound = float(guided_lower_bound)
        self.peg_choice = peg
        self.clearance = float(clearance)
        self.grasp_angle = np.deg2rad(grasp_angle_deg)
        self.pose_noise_pos = float(pose_noise_pos)
        self.pose_noise_rot = np.deg2rad(pose_noise_rot_deg)
        self.pre_insertion_range = tuple(pre_insertion_range)
        self.board_position_low = np.asarray(board_position_low, dtype=np.float64)
        self.board_position_high = np.asarray(board_position_high, dtype=np.float64)
        self.board_tilt = np.deg2rad(board_tilt_deg)
        self.board_azimuth = np.deg2rad(board_azimuth_deg)
        self.board_roll = np.deg2rad(board_roll_deg)
        self.action_pos_scale = float(action_pos_scale)
        self.action_rot_scale = float(action_rot_scale)
        self._sim_freq, self._control_freq = int(sim_freq), int(control_freq)
        if reconfiguration_freq is None:
            reconfiguration_freq = 1 if peg == "all" else 0
        backend = kwargs.get("sim_backend", "auto")
        gpu = backend not in ("cpu", "physx_cpu") and (backend != "auto" or kwargs.get("num_envs", 1) > 1)
        # CPU arms: joint targets from our pinocchio IK (control/ik.py: 40x faster than pd_ee_pose's CPU IK and
        # inside the joint limits); GPU arms: ManiSkill's batched differential IK of pd_ee_pose
        control_mode = "pd_ee_pose" if gpu and robot_uids != "floating_panda_gripper" else "pd_joint_pos"
        kwargs.setdefault("control_mode", control_mode)
        if kwargs["control_mode"] != control_mode:
            raise ValueError(
                f"FMBPegInsert-v1 acts in object space through {control_mode!r} for {robot_uids}; "
                f"got control_mode={kwargs['control_mode']!r}"
            )
        super().__init__(*args, robot_uids=robot_uids, reconfiguration_freq=reconfiguration_freq, **kwargs)
        # the policy acts on the object: a delta pose (translation, axis-angle) in the world frame, scaled to [-1, 1]
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        self.action_space = (
            self.single_action_space
            if self.num_envs == 1
            else spaces.Box(-1.0, 1.0, shape=(self.num_envs, 6), dtype=np.float32)
        )

    # ------------------------------------------------------------------ configuration
    @property
    def _default_sim_config(self):
        return contact_sim_config(sim_freq=self._sim_freq, control_freq=self._control_freq)

    @property
    def _default_sensor_configs(self):
        return []

    @property
    def _default_human_render_camera_configs(self):
        # framed on the board workspace (x 0.45-0.6, y +-0.15, z 0.15-0.3) and the hand above it
        pose = sapien_utils.look_at(eye=[0.95, -0.42, 0.5], target=[0.5, 0.0, 0.27])
        return CameraConfig("render_camera", pose=pose, width=512, height=384, fov=0.75, near=0.01, far=10)

    # ------------------------------------------------------------------ loading
    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose())
        self._arm_ik = None
        if self.robot_uids != "floating_panda_gripper" and self.control_mode == "pd_joint_pos":
            joints = tuple(self.agent.arm_joint_names)
            active = [j.name for j in self.agent.robot.get_active_joints()]
            if list(active[: len(joints)]) != list(joints):
                raise RuntimeError(f"{self.robot_uids}: arm joints {joints} are not the first active joints {active}")
            self._arm_ik = _arm_ik(str(self.agent.urdf_path), self.agent.ee_link_name, joints)

    def _load_scene(self, options: dict):
        build_ground(self.scene, floor_width=4, altitude=0.0)
        rng = np.random.default_rng(int(self._episode_seed[0]) if self._episode_seed is not None else 0)
        if self.peg_choice == "all":
            names = [PEG_NAMES[i] for i in rng.integers(0, len(PEG_NAMES), size=self.num_envs)]
        else:
            names = [self.peg_choice] * self.num_envs
        self.peg_names = names
        pegs, boards = [], []
        self._assets = {}
        for name in sorted(set(names)):
            asset = load_fmb_asset(name, self.clearance)
            self._assets[name] = asset
            idxs = [i for i, n in enumerate(names) if n == name]
            pegs.append(
                build_pieces_actor(
                    self.scene,
                    f"peg_{name}",
                    asset.peg_pieces,
                    density=1000.0,
                    color=(0.85, 0.45, 0.15),
                    initial_pose=sapien.Pose(p=[0.5, 0.0, 0.5]),
                    scene_idxs=idxs,
                )
            )
            boards.append(
                build_pieces_actor(
                    self.scene,
                    f"board_{name}",
                    asset.board_pieces,
                    body_type="kinematic",
                    color=(0.25, 0.45, 0.75),
                    initial_pose=sapien.Pose(p=[0.5, 0.0, 0.2]),
                    scene_idxs=idxs,
                )
            )
        # The held part is weightless (the paper assumes light parts in stable grasps); the robot's own weight is
        # balanced by ManiSkill's passive-force compensation. So gravity does not bias the motion in any direction.
        for actor in pegs:
            for obj in actor._objs:
                obj.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent).disable_gravity = True
        self.peg = Actor.merge(pegs, "peg") if len(pegs) > 1 else pegs[0]
        self.board = Actor.merge(boards, "board") if len(boards) > 1 else boards[0]
        self._set_collision_filters(pegs)
        # per-env constants of the loaded pegs (metres)
        meta = [self._assets[n].meta for n in names]
        self.goal_depth = torch.tensor([m["goal_depth"] for m in meta], device=self.device)
        self.grasp_height = torch.tensor([m["grasp_height"] for m in meta], device=self.device)
        self.peg_half_width = torch.tensor([0.5 * m["width_x"] for m in meta], device=self.device)
        # The rigid grasp: a D6 joint from the tool frame to the peg, re-posed at each reset. Translation is locked;
        # PhysX leaves the angular axes of SAPIEN's drive free whatever their limits, so a stiff slerp drive holds the
        # rotation (1e4 N m/rad: 0.05 mrad under a 0.5 N m contact torque).
        self.grasp_joint = self.scene.create_drive(self.agent.tcp, sapien.Pose(), self.peg, sapien.Pose())
        for joint in self.grasp_joint._objs:
            joint.set_limit_x(0, 0)
            joint.set_limit_y(0, 0)
            joint.set_limit_z(0, 0)
            joint.set_drive_property_slerp(GRASP_ROT_STIFFNESS, GRASP_ROT_DAMPING, 1e10, "force")
            joint.set_drive_target(sapien.Pose())

    def _set_collision_filters(self, pegs: list[Actor]) -> None:
        """Peg: in group 2, hits only what accepts group 2 (board, ground); the robot accepts group 1 only."""
        for actor in pegs:
            for obj in actor._objs:
                for shape in obj.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent).collision_shapes:
                    g = shape.get_collision_groups()
                    shape.set_collision_groups([_PEG_GROUP, _PEG_GROUP, g[2], g[3]])
        for link in self.agent.robot.get_links():
            for obj in link._objs:
                for shape in obj.collision_shapes:
                    g = shape.get_collision_groups()
                    shape.set_collision_groups([g[0] | _ROBOT_GROUP, _ROBOT_GROUP, g[2], g[3]])
        for actor in [self.board, *self.scene.actors.values()]:
            if actor is self.peg or actor.name.startswith("peg"):
                continue
            for obj in actor._objs:
                comp = obj.find_component_by_type(sapien.physx.PhysxRigidBaseComponent)
                for shape in comp.collision_shapes if comp is not None else []:
                    g = shape.get_collision_groups()
                    shape.set_collision_groups([g[0] | _PEG_GROUP | _ROBOT_GROUP, g[1] | _PEG_GROUP | 1, g[2], g[3]])

    # ------------------------------------------------------------------ episodes
    def _sample_board_pose(self, rng: np.random.Generator) -> np.ndarray:
        position = rng.uniform(self.board_position_low, self.board_position_high)
        tilt = rng.uniform(*self.board_tilt)
        azimuth = rng.uniform(*self.board_azimuth)
        roll = rng.uniform(-self.board_roll, self.board_roll)
        # the hole axis (board +z) leans from vertical towards -azimuth so the insertion pushes away from the robot
        axis = np.array([-np.sin(tilt) * np.cos(azimuth), -np.sin(tilt) * np.sin(azimuth), np.cos(tilt)])
        return np.concatenate([position, _quat_from_matrix_np(_look_rotation(axis, roll))])

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        seeds = [int(self._episode_seed[int(i)]) for i in env_idx.tolist()]
        grasp_rot = np.stack([_random_rotation(_rng(s, 1), self.grasp_angle) for s in seeds])
        noise = [_rng(s, 2) for s in seeds]
        noise_t = np.stack([_random_translation(r, self.pose_noise_pos) for r in noise])
        noise_r = np.stack([_random_rotation(r, self.pose_noise_rot) for r in noise])
        pre = np.array([_rng(s, 3).uniform(*self.pre_insertion_range) for s in seeds])
        # path-guided reset: the tip starts at a height uniform in [lower_bound * pre, pre] above the opening
        lower = float(options.get("guided_lower_bound", self.guided_lower_bound))
        if not 0.0 <= lower <= 1.0:
            raise ValueError(f"guided_lower_bound must be in [0, 1], got {lower}")
        if self.reset_mode == "guided":
            start_height = np.array([_rng(s, 4).uniform(lower, 1.0) for s in seeds]) * pre
        else:
            start_height = pre.copy()
        if "grasp" in options:  # explicit nominal grasp: the tool frame in the peg frame [x, y, z, qw, qx, qy, qz]
            grasp_tcp_in_peg = np.broadcast_to(np.asarray(options["grasp"], dtype=np.float64), (b, 7)).copy()
        else:
            grasp_tcp_in_peg = self._nominal_grasps(env_idx, grasp_rot)
        given = options.get("board_pose")
        if given is not None:
            board = np.broadcast_to(np.asarray(given, dtype=np.float64).reshape(-1, 7), (b, 7)).copy()
            board[:, 3:] /= np.linalg.norm(board[:, 3:], axis=1, keepdims=True)
            self._planned_start_qpos = None
        else:
            draws = [self._sample_reachable_board(s, _rng(s, 0), g, p) for s, g, p in zip(seeds, grasp_tcp_in_peg, pre)]
            board = np.stack([d[0] for d in draws])
            self._planned_start_qpos = draws[0][1] if b == 1 else None
        self._set_task_instance(env_idx, board, grasp_tcp_in_peg, noise_t, noise_r, pre, start_height)

    def _sample_reachable_board(
        self, seed: int, rng: np.random.Generator, grasp: np.ndarray, pre: float
    ) -> tuple[np.ndarray, torch.Tensor | None]:
        """Draw board poses from the board's own stream until the arm can follow the whole path (CPU arms).

        Returns the board pose and the arm's joint positions at the path's start (``None`` for the free gripper and
        batched envs, which take the first draw). Raises if no draw is reachable: an unreachable pose would throw the
        arm against its joint limits or into the board, which is a broken task instance, not a hard one.
        """
        if self.robot_uids == "floating_panda_gripper" or self.gpu_sim_enabled or self.num_envs != 1:
            return self._sample_board_pose(rng), None
        reasons: dict[str, int] = {}
        for _ in range(MAX_BOARD_DRAWS):
            board = self._sample_board_pose(rng)
            qpos, why = self._plan_arm_path(board, grasp, pre)
            if qpos is not None:
                return board, qpos
            reasons[why] = reasons.get(why, 0) + 1
        raise RuntimeError(
            f"FMBPegInsert-v1: no reachable board pose for {self.robot_uids} in {MAX_BOARD_DRAWS} draws "
            f"(seed {seed}, rejections {reasons}); narrow board_position_low/high or board_tilt_deg"
        )

    def _plan_arm_path(self, board: np.ndarray, grasp: np.ndarray, pre: float) -> tuple[torch.Tensor | None, str]:
        """Check that the arm can track the straight path from ``pre`` above the hole to the inserted pose.

        The start is solved from a few seeds; then IK is chained along the path from the previous solution, as
        ManiSkill's ``pd_ee_pose`` controller does at each control step. Every waypoint must be reached within
        1 mm / 1 deg, ``JOINT_LIMIT_MARGIN`` inside the joint limits, with the arm clear of ground and board.
        Returns (start joint positions or None, the reason for a rejection).
        """
        t = torch.as_tensor(np.stack([board, grasp]), dtype=torch.float32, device=self.device)
        board_pose, tcp_in_peg = Pose.create(t[:1]), Pose.create(t[1:])
        up = quaternion_apply(board_pose.q, torch.tensor([[0.0, 0.0, 1.0]], device=self.device))
        offsets = np.linspace(float(pre), -float(self.goal_depth[0]), REACH_WAYPOINTS)
        tcps = [Pose.create_from_pq(board_pose.p + up * float(o), board_pose.q) * tcp_in_peg for o in offsets]
        why = "ik"
        for q_start in self._ik_candidates(tcps[0]):
            ok, why = self._arm_clear_of(board_pose)
            q = q_start
            for tcp in tcps[1:]:
                if not ok:
                    break
                q = self._solve_ik(tcp, [q])
                if q is None:
                    ok, why = False, "ik along path"
                else:
                    ok, why = self._arm_clear_of(board_pose)
            if ok:
                return q_start, ""
        return None, why

    def _ik_seeds(self, tcp: Pose) -> list[torch.Tensor]:
        """Deterministic IK seeds: the rest pose turned towards the target, the wrist turned by 0, +-90, 180 deg."""
        rest = torch.as_tensor(self.agent.keyframes["rest"].qpos, dtype=torch.float32, device=self.device)[None]
        limits = self.agent.robot.get_qlimits()[0]
        wrist = len(self.agent.arm_joint_names) - 1
        seeds = []
        for turn in (0.0, np.pi / 2, -np.pi / 2, np.pi, -np.pi):
            q = rest.clone()
            q[0, 0] = torch.atan2(tcp.p[0, 1], tcp.p[0, 0])
            q[0, wrist] += turn
            if limits[wrist, 0] <= q[0, wrist] <= limits[wrist, 1]:
                seeds.append(q)
        return seeds

    def _ik_candidates(self, tcp: Pose):
        """Distinct joint-limit-respecting IK solutions for ``tcp``, one per seed that yields one (a generator)."""
        for seed in self._ik_seeds(tcp):
            q = self._solve_ik(tcp, [seed])
            if q is not None:
                yield q

    def _solve_ik(self, tcp: Pose, seeds: list[torch.Tensor]) -> torch.Tensor | None:
        """Joint positions putting the tool at ``tcp`` within 1 mm / 1 deg and ``JOINT_LIMIT_MARGIN`` inside the limits.

        ManiSkill's CPU IK (pinocchio) ignores joint limits; a solution outside them is clamped to the margin and
        re-solved from there (a few times), which walks it back along the arm's null space when the target allows.
        Leaves the robot at the returned joint positions.
        """
        limits = self.agent.robot.get_qlimits()[0]
        for q0 in seeds:
            qpos = q0.clone()
            for _ in range(IK_LIMIT_RETRIES):
                q = self._arm_ik_solve(tcp, qpos.clone())
                if q is None:
                    break
                n = q.shape[1]
                low, high = limits[:n, 0] + JOINT_LIMIT_MARGIN, limits[:n, 1] - JOINT_LIMIT_MARGIN
                inside = bool(((q[0] >= low) & (q[0] <= high)).all())
                qpos[:, :n] = torch.minimum(torch.maximum(q, low), high)
                if not inside:
                    continue
                self.agent.robot.set_qpos(qpos)
                err = self.agent.tcp.pose.inv() * tcp
                angle = 2 * torch.acos(err.q[:, 0].abs().clamp(max=1.0))
                if torch.linalg.norm(err.p) <= 1e-3 and angle <= np.deg2rad(1.0):
                    return qpos
                break
        return None

    def _arm_clear_of(self, board_pose: Pose) -> tuple[bool, str]:
        """A cheap collision screen of the robot's current configuration against ground and board.

        Points along the arm's skeleton (segments between consecutive link origins from the first moving link up to
        the wrist; the hand and fingers sit next to the board by design) must stay ``ARM_GROUND_CLEARANCE`` above the
        ground and ``ARM_BOARD_CLEARANCE`` away from the board's box.
        """
        links = self.agent.robot.get_links()
        names = [link.name for link in links]
        root = self.agent.robot.root.name
        keep = [
            links[i].pose.p[0]
            for i, n in enumerate(names)
            if n != root and not any(k in n for k in ("finger", "tcp", "hand", "eef", "link7", "link8"))
        ]
        pts = torch.stack(keep)
        s = torch.linspace(0.0, 1.0, 5, device=pts.device)[:, None, None]
        pts = (pts[:-1][None] * (1 - s) + pts[1:][None] * s).reshape(-1, 3)
        if (pts[:, 2] < ARM_GROUND_CLEARANCE).any():
            return False, "ground"
        local = quaternion_apply(quaternion_invert(board_pose.q).expand(len(pts), 4), pts - board_pose.p)
        half = BOARD_HALF_EXTENT.to(pts.device)
        centre = torch.tensor([0.0, 0.0, -half[2]], device=pts.device)
        outside = ((local - centre).abs() - half).clamp(min=0.0)
        if (torch.linalg.norm(outside, dim=1) < ARM_BOARD_CLEARANCE).any():
            return False, "board"
        return True, ""

    def _nominal_grasps(self, env_idx: torch.Tensor, grasp_rot: np.ndarray) -> np.ndarray:
        """Top-down grasp at the grasp height (tool z along -peg z, fingers closing along peg x), then rotated."""
        base_q = np.array([0.0, 1.0, 0.0, 0.0])  # rotation of pi about x: tool z = -peg z
        out = np.zeros((len(env_idx), 7))
        heights = self.grasp_height[env_idx].cpu().numpy()
        for k in range(len(env_idx)):
            q = quaternion_multiply(torch.as_tensor(_quat_from_axis_angle_np(grasp_rot[k])), torch.as_tensor(base_q))
            out[k] = np.concatenate([[0.0, 0.0, heights[k]], q.numpy()])
        return out

    def _set_task_instance(self, env_idx, board, grasp_tcp_in_peg, noise_t, noise_r, pre, start_height) -> None:
        """Place board, path, robot and peg for the given task instance (all numpy arrays, metres, wxyz).

        The planned path always runs from ``pre`` above the opening to the goal; the part starts on it at
        ``start_height`` above the opening (``pre`` for nominal resets, lower for path-guided ones).
        """
        dev, f32 = self.device, torch.float32
        b = len(env_idx)
        if not hasattr(self, "board_pose") or self.board_pose.shape[0] != self.num_envs:
            n = self.num_envs
            self.board_pose = torch.zeros((n, 7), device=dev)
            self.goal_pose = torch.zeros((n, 7), device=dev)
            self.insertion_axis = torch.zeros((n, 3), device=dev)
            self.path_poses = torch.zeros((n, PATH_WAYPOINTS, 7), device=dev)
            self.nominal_grasp = torch.zeros((n, 7), device=dev)  # peg pose in the tool frame, as planned
            self.true_grasp = torch.zeros((n, 7), device=dev)  # peg pose in the tool frame, as it really is
            self._prev_peg_pose = torch.zeros((n, 7), device=dev)
            self.start_height = torch.zeros(n, device=dev)  # tip height above the opening at reset (m)
            self._potential = torch.full((n,), float("nan"), device=dev)  # shaping potential after the last step
        board_t = torch.as_tensor(board, dtype=f32, device=dev)
        board_pose = Pose.create_from_pq(board_t[:, :3], board_t[:, 3:])
        self.board.set_pose(board_pose)
        self.board_pose[env_idx] = board_t
        up = quaternion_apply(board_t[:, 3:], torch.tensor([0.0, 0.0, 1.0], device=dev).expand(b, 3))
        self.insertion_axis[env_idx] = -up
        goal_p = board_t[:, :3] - up * self.goal_depth[env_idx, None]
        self.goal_pose[env_idx] = torch.cat([goal_p, board_t[:, 3:]], dim=1)
        start_p = board_t[:, :3] + up * torch.as_tensor(pre, dtype=f32, device=dev)[:, None]
        s = torch.linspace(0.0, 1.0, PATH_WAYPOINTS, device=dev)[None, :, None]
        path_p = start_p[:, None] * (1 - s) + goal_p[:, None] * s
        self.path_poses[env_idx] = torch.cat([path_p, board_t[:, None, 3:].expand(b, PATH_WAYPOINTS, 4)], dim=2)
        # grasps: nominal (what the controller knows) and true (nominal composed with the in-hand error)
        g = torch.as_tensor(grasp_tcp_in_peg, dtype=f32, device=dev)
        tcp_in_peg = Pose.create_from_pq(g[:, :3], g[:, 3:])
        peg_in_tcp = tcp_in_peg.inv()
        err = Pose.create_from_pq(
            torch.as_tensor(noise_t, dtype=f32, device=dev),
            axis_angle_to_quaternion(torch.as_tensor(noise_r, dtype=f32, device=dev)),
        )
        true_peg_in_tcp = err * peg_in_tcp
        self.nominal_grasp[env_idx] = peg_in_tcp.raw_pose
        self.true_grasp[env_idx] = true_peg_in_tcp.raw_pose
        # robot at the start pose on the path, computed through the nominal grasp
        height = torch.as_tensor(start_height, dtype=f32, device=dev)[:, None]
        self.start_height[env_idx] = height[:, 0]
        self._potential[env_idx] = float("nan")  # the first step of an episode gets no shaping term
        start_obj = Pose.create_from_pq(board_t[:, :3] + up * height, board_t[:, 3:])
        tcp_target = start_obj * tcp_in_peg
        self._place_robot(env_idx, tcp_target)
        for k, i in enumerate(env_idx.tolist()):
            joint = self.grasp_joint._objs[i] if len(self.grasp_joint._objs) > 1 else self.grasp_joint._objs[0]
            joint.set_pose_in_parent(Pose.create(true_peg_in_tcp.raw_pose[k : k + 1]).sp)
            joint.set_pose_in_child(sapien.Pose())
        tcp_now = tcp_target if self.gpu_sim_enabled else Pose.create(self.agent.tcp.pose.raw_pose[env_idx])
        peg_pose = tcp_now * true_peg_in_tcp
        self.peg.set_pose(peg_pose)
        self.peg.set_linear_velocity(torch.zeros((b, 3), device=dev))
        self.peg.set_angular_velocity(torch.zeros((b, 3), device=dev))
        self._prev_peg_pose[env_idx] = peg_pose.raw_pose
        if self.admittance is not None:
            if not hasattr(self, "_admittance") or self._admittance.offset.shape[0] != self.num_envs:
                self._admittance = zero_admittance_state(self.num_envs, device=dev)
                self._command = torch.zeros((self.num_envs, 7), device=dev)
                self.contact_wrench = torch.zeros((self.num_envs, 6), device=dev)
            self._admittance = reset_admittance_state(self._admittance, env_idx)
            self._command[env_idx] = (tcp_now * peg_in_tcp).raw_pose

    def _place_robot(self, env_idx: torch.Tensor, tcp_target: Pose) -> None:
        """Put the robot's tool frame at ``tcp_target`` (world), by IK for arms and exactly for the free gripper."""
        b = len(env_idx)
        robot = self.agent.robot
        if self.robot_uids == "floating_panda_gripper":
            # the free gripper's base is aligned with the start pose, so its Euler joints stay far from gimbal lock
            base = tcp_target * self._floating_tcp_offset().inv()
            robot.set_pose(base)
            self._floating_base = Pose.create(base.raw_pose.clone())
            qpos = torch.zeros((b, robot.max_dof), device=self.device)
        else:
            qpos = getattr(self, "_planned_start_qpos", None) if b == 1 else None
            self._planned_start_qpos = None
            if qpos is not None:  # a guided start lies further along the planned path: chain IK from its start
                qpos = self._solve_ik(tcp_target, [qpos])
            if qpos is None and b == 1:  # an explicit board pose: plan here, and say so if the arm cannot follow
                board, grasp = self.board_pose[env_idx], Pose.create(self.nominal_grasp[env_idx]).inv().raw_pose
                pre = float(torch.linalg.norm(self.path_poses[env_idx, 0, :3] - board[:, :3]))
                qpos, why = self._plan_arm_path(board[0].cpu().numpy(), grasp[0].cpu().numpy(), pre)
                if qpos is None:
                    logger.warning(f"FMBPegInsert-v1: the {self.robot_uids} cannot follow the path ({why})")
            if qpos is None:  # unreachable (explicit board pose) or batched: best effort, inside the joint limits
                rest = torch.as_tensor(self.agent.keyframes["rest"].qpos, dtype=torch.float32, device=self.device)
                qpos = rest.expand(b, -1).clone()
                arm_q = self._arm_ik_solve(tcp_target, qpos.clone())
                if arm_q is not None:
                    limits = self.agent.robot.get_qlimits()[0, : arm_q.shape[1]]
                    qpos[:, : arm_q.shape[1]] = torch.minimum(torch.maximum(arm_q, limits[:, 0]), limits[:, 1])
            qpos = qpos.clone()
        if "gripper" in self.agent.controller.controllers:
            qpos[:, -2:] = self.peg_half_width[env_idx, None].clamp(max=0.04)
        robot.set_qpos(qpos)
        robot.set_qvel(torch.zeros_like(qpos))

    def _arm_ik_solve(self, tcp_world: Pose, qpos: torch.Tensor) -> torch.Tensor | None:
        """Arm joint positions ``(b, arm dof)`` putting the tool at ``tcp_world``, searched from ``qpos``.

        CPU: :class:`~mani_assembly.control.ik.ArmIK` (best effort, inside the joint limits). GPU: the arm
        controller's own IK (``pd_ee_pose``), which returns None where it fails.
        """
        if self._arm_ik is None:
            return self.agent.controller.controllers["arm"].kinematics.compute_ik(tcp_world, qpos)
        local = pose_matrices(self.agent.robot.pose.inv() * tcp_world).double().cpu().numpy()
        n = len(self.agent.arm_joint_names)
        q0 = qpos[:, :n].double().cpu().numpy()
        out = [self._arm_ik.solve(m, q).q for m, q in zip(local, np.broadcast_to(q0, (len(local), n)))]
        return torch.as_tensor(np.stack(out), dtype=torch.float32, device=self.device)

    def _floating_tcp_offset(self) -> Pose:
        """The tool frame in the free gripper's base frame at zero joint positions."""
        if not hasattr(self, "_tcp_offset"):
            robot = self.agent.robot
            qpos = torch.zeros((self.num_envs, robot.max_dof), device=self.device)
            robot.set_pose(Pose.create_from_pq(torch.zeros((self.num_envs, 3), device=self.device)))
            robot.set_qpos(qpos)
            self._tcp_offset = Pose.create(self.agent.tcp.pose.raw_pose.clone())
        return self._tcp_offset

    # ------------------------------------------------------------------ actions
    def _step_action(self, action):
        if action is not None:
            action = torch.as_tensor(np.asarray(action) if not isinstance(action, torch.Tensor) else action)
            action = action.to(device=self.device, dtype=torch.float32).reshape(-1, 6)
            if not torch.isfinite(action).all():
                bad = (~torch.isfinite(action).all(dim=1)).nonzero().flatten().tolist()
                raise ValueError(
                    f"FMBPegInsert-v1: action has NaN or inf entries (envs {bad}); the sim was not stepped"
                )
            action = self._object_action_to_agent_action(action.clamp(-1.0, 1.0))
        return super()._step_action(action)

    def believed_object_pose(self) -> Pose:
        """The tool pose composed with the *nominal* grasp: where the controller thinks the object is."""
        return self.agent.tcp.pose * Pose.create(self.nominal_grasp)

    def command_reference(self) -> Pose:
        """The pose that actions are deltas of: the commanded (virtual) object pose under admittance control,
        else the believed object pose."""
        if self.admittance is not None:
            return Pose.create(self._command)
        return self.believed_object_pose()

    def object_target(self, action: torch.Tensor) -> Pose:
        """The object pose an action asks for: :meth:`command_reference` moved by the scaled world-frame delta.

        Under admittance control the commanded pose is kept within ``command_lead`` (m) and ``10 * command_lead``
        (rad) of the believed pose, so a blocked part is not wound up against its obstacle.
        """
        base = self.command_reference()
        dp = action[:, :3] * self.action_pos_scale
        dq = axis_angle_to_quaternion(action[:, 3:] * self.action_rot_scale)
        target = torch.cat([base.p + dp, quaternion_multiply(dq, base.q)], dim=1)
        if self.admittance is not None:
            believed = self.believed_object_pose().raw_pose
            lead = believed.clone()
            offset = target[:, :3] - believed[:, :3]
            norm = torch.linalg.vector_norm(offset, dim=1, keepdim=True).clamp(min=1e-12)
            lead[:, :3] = believed[:, :3] + offset * (self.command_lead / norm).clamp(max=1.0)
            rot = quaternion_to_axis_angle(quaternion_multiply(target[:, 3:], quaternion_invert(believed[:, 3:])))
            angle = torch.linalg.vector_norm(rot, dim=1, keepdim=True).clamp(min=1e-12)
            rot = rot * (10.0 * self.command_lead / angle).clamp(max=1.0)
            lead[:, 3:] = quaternion_multiply(axis_angle_to_quaternion(rot), believed[:, 3:])
            self._command = lead
            target = lead
        return Pose.create(target)

    def _object_action_to_agent_action(self, action: torch.Tensor) -> torch.Tensor:
        tcp_world = self.object_target(action) * Pose.create(self.nominal_grasp).inv()
        if self.admittance is not None:  # the contact wrench offsets the tool target (mass-spring-damper)
            tcp_world = Pose.create(apply_admittance_offset(tcp_world.raw_pose, self._admittance.offset))
        return self._tcp_target_to_agent_action(tcp_world)

    def _after_control_step(self):
        if self.admittance is not None:
            dt = 1.0 / self._control_freq
            self.contact_wrench = contact_wrench(self.scene, self.peg, self.agent.tcp.pose.p, 1.0 / self._sim_freq)
            self._admittance = admittance_step(self._admittance, self.contact_wrench, self.admittance, dt)

    def _tcp_target_to_agent_action(self, tcp_world: Pose) -> torch.Tensor:
        if self.robot_uids == "floating_panda_gripper":
            # exact inverse of the free gripper's chain: translation x, y, z then rotations about x, y, z
            local = self._floating_base.inv() * tcp_world * self._floating_tcp_offset().inv()
            angles = matrix_to_euler_angles(quaternion_to_matrix(local.q), "XYZ")
            arm = torch.cat([local.p, angles], dim=1)
        elif self._arm_ik is not None:
            arm = self._arm_ik_solve(tcp_world, self.agent.robot.get_qpos())
        else:
            local = self.agent.robot.pose.inv() * tcp_world
            arm = torch.cat([local.p, matrix_to_euler_angles(quaternion_to_matrix(local.q), "XYZ")], dim=1)
        if "gripper" not in self.agent.controller.controllers:
            return arm
        low, high = -0.01, 0.04  # the Panda gripper controller's range (normalized to [-1, 1])
        width = self.peg_half_width[:, None].clamp(max=high)
        gripper = 2.0 * (width - low) / (high - low) - 1.0
        return torch.cat([arm, gripper], dim=1)

    def _before_control_step(self):
        self._prev_peg_pose = self.peg.pose.raw_pose.clone()

    # ------------------------------------------------------------------ evaluation and observations
    def peg_tip_in_board(self) -> torch.Tensor:
        """The peg tip (peg frame origin) in the board frame, ``(num_envs, 3)``."""
        board = Pose.create(self.board_pose)
        return (board.inv() * self.peg.pose).p

    def evaluate(self) -> dict:
        tip = self.peg_tip_in_board()
        depth = -tip[:, 2]
        lateral = torch.linalg.norm(tip[:, :2], dim=1)
        success = (depth >= SUCCESS_DEPTH) & (lateral <= SUCCESS_LATERAL)
        return dict(success=success, depth=depth, lateral=lateral)

    def peg_velocity(self) -> torch.Tensor:
        """Linear and angular velocity of the peg (world), from pose differences over the last control step.

        PhysX's reported body velocity is off by ~8 mm/s under joints at rest (docs/physics.md), so we difference
        poses instead.
        """
        now = self.peg.pose.raw_pose
        prev = self._prev_peg_pose
        lin = (now[:, :3] - prev[:, :3]) * self._control_freq
        dq = quaternion_multiply(now[:, 3:], quaternion_invert(prev[:, 3:]))
        ang = quaternion_to_axis_angle(dq) * self._control_freq
        return torch.cat([lin, ang], dim=1)

    def _get_obs_extra(self, info: dict):
        velocity = self.peg_velocity()
        return dict(
            tcp_pose=self.agent.tcp.pose.raw_pose,
            peg_pose=self.peg.pose.raw_pose,
            peg_vel=velocity,
            goal_pose=self.goal_pose,
            insertion_axis=self.insertion_axis,
            nominal_grasp=self.nominal_grasp,
        )

    def compute_sparse_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return info["success"].float()

    def shaping_potential(self) -> torch.Tensor:
        """Potential in [0, 1] of the true peg pose relative to the hole (board frame).

        Two coarse terms keep a gradient over the whole start distribution (centimetres, tens of degrees):
        ``0.25 * (1 - tanh(lateral / 2 cm))`` and ``0.25 * (1 - tanh(angle / 0.3 rad))`` (angle: peg vs goal
        orientation). A fine term pays the descent only when the part is lined up to the clearance's scale:
        ``0.5 * (1 - tanh(lateral / 2 mm + angle / 0.035 rad)) * progress``, with ``progress`` rising linearly from
        the pre-insertion height to the success depth.
        """
        tip = self.peg_tip_in_board()
        lateral = torch.linalg.norm(tip[:, :2], dim=1)
        dq = quaternion_multiply(self.peg.pose.q, quaternion_invert(self.goal_pose[:, 3:]))
        angle = 2.0 * torch.acos(dq[:, 0].abs().clamp(max=1.0))
        coarse = 0.25 * (1.0 - torch.tanh(lateral / 0.02)) + 0.25 * (1.0 - torch.tanh(angle / 0.3))
        fine = 1.0 - torch.tanh(lateral / 0.002 + angle / 0.035)
        top = self.path_poses[:, 0, :3] - self.board_pose[:, :3]
        pre = torch.linalg.norm(top, dim=1)
        progress = ((pre - tip[:, 2]) / (pre + SUCCESS_DEPTH)).clamp(0.0, 1.0)
        return coarse + 0.5 * fine * progress

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        """Success (10) plus potential-based shaping ``10 * (phi(s') - phi(s))`` (Ng et al. 1999, gamma ~ 1).

        Shaping by differences leaves the optimal policies of the sparse task unchanged and pays nothing for
        lingering, so the success termination is never worth postponing. Not the paper's reward (it trains on the
        sparse success alone); offered because sparse PPO needs far more samples than a CPU gives (docs/baselines).
        """
        phi = self.shaping_potential()
        prev = torch.where(torch.isnan(self._potential), phi, self._potential)
        self._potential = phi.clone()
        return 10.0 * info["success"].float() + 10.0 * (phi - prev)

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return self.compute_dense_reward(obs, action, info) / 10.0

    # ------------------------------------------------------------------ reset info
    def reset(self, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        info.update(
            board_pose=self.board_pose.clone(),
            insertion_axis=self.insertion_axis.clone(),
            goal_pose=self.goal_pose.clone(),
            path=self.path_poses.clone(),
            peg=list(self.peg_names),
        )
        return obs, info
