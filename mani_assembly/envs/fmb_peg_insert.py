"""FMBPegInsert-v1: insert one of the 8 FMB pegs, held by a robot, into its board placed anywhere in SE(3).

The FMB-specific part of the task: the pegs and boards, the board's placement and the top-down nominal grasp. The
insertion itself (grasp and in-hand error, actions through admittance, arm drivers, success, observations, rewards)
is the shared insertion core of :mod:`mani_assembly.envs.insertion`.
"""

from __future__ import annotations

import numpy as np
import sapien
import torch
from mani_skill import logger
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.building.ground import build_ground
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply, quaternion_multiply
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.pose import Pose

from mani_assembly.cad import fmb
from mani_assembly.cad.fmb import PEG_NAMES, PRESETS
from mani_assembly.cad.fmb_assets import load_fmb_asset
from mani_assembly.envs.insertion.arms import ObstacleBox
from mani_assembly.envs.insertion.env import DEFAULT_ADMITTANCE, InsertionEnv
from mani_assembly.envs.insertion.sampling import PLACEMENT, episode_rng, quat_from_axis_angle, tilted_placement
from mani_assembly.protocol import ENV_HORIZON_LIMITS, FMB_PRESET
from mani_assembly.sim.actors import build_pieces_actor

SUCCESS_DEPTH = 0.01  # m: the paper's "initial alignment", the peg tip 1 cm inside the hole
SUCCESS_LATERAL = 0.005  # m: the tip must be inside the hole's footprint, not beside the board
BOARD_HALF_EXTENT = torch.tensor([0.5 * fmb.BOARD_SIZE, 0.5 * fmb.BOARD_SIZE, 0.5 * fmb.BOARD_THICKNESS]) * 1e-3
REACH_WAYPOINTS = 6  # path poses, start to goal, that IK must reach chained as the controller does
MAX_BOARD_DRAWS = 50  # redraws of the board pose (its own random stream) until an arm can follow the path


@register_env("FMBPegInsert-v1", max_episode_steps=ENV_HORIZON_LIMITS["FMBPegInsert-v1"])
class FMBPegInsertEnv(InsertionEnv):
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
    - the pose error (every reset): a translation of norm uniform in [0, ``pose_noise_pos``] (default 4 mm) and a
      rotation of angle uniform in [0, ``pose_noise_rot_deg``] (default 4 deg), both in random directions, read as
      ``noise_mode`` (``mani_assembly.protocol``): ``in_hand`` (default, the benchmark's), the true grasp
      is off the planned one by it and the true peg pose is observed; ``hidden``, the same physical error, and the
      observed peg pose is the believed one (tool pose through the planned grasp), so the error shows only through
      contact; ``observation`` (unranked: a blind push passes it), the grasp is exact and the observed peg pose
      (``peg_pose``, the wrappers, the motion tracker's belief, the shaping) is off by it, the same error all
      episode;
    - the pre-insertion distance (every reset): tip uniform in ``pre_insertion_range`` (default 5-10 cm) above the hole
      opening along its axis. The planned path is the straight line from there to the inserted pose;
    - the start on the path (every reset, ``reset_mode="guided"`` only): the path from ``pre`` above the opening to
      5 mm inside the hole, the tip at a fraction uniform in ``[guided_lower_bound, 1]`` of it from the inner end
      (``options["guided_lower_bound"]`` overriding the knob; the reverse curriculum of ``mani_assembly.curriculum``).
      A start inside the hole puts the true peg on the axis, whatever the noise. ``reset_mode="nominal"`` always
      starts at ``pre``.
    The board pose is drawn from its own random stream: the same seed gives the same grasp, error and path wherever
    the board stands. A reset without a seed draws a new instance, reproducibly from the first seed
    (ManiSkill's ``enhanced_determinism``, on by default here).

    **Board:** ``preset="paper"`` (default, the benchmark's): 0.5 mm per side and a 2 mm x 45 deg lead-in chamfer;
    ``preset="hard"``: 0.5 mm, sharp edges (``fmb.PRESETS``; the table behind the choice is in docs/physics.md).

    **Success Conditions:**
    - the peg tip is at least 10 mm inside the hole along its axis (``depth >= 0.01``) and within 5 mm of the hole
      axis (``lateral <= 0.005``), both measured in the board frame from the true peg pose; there is no condition
      on the orientation.

    **Rewards:** ``sparse`` (default, the paper's): 1 on success, and success terminates. ``dense``: 10 on success
    plus potential-based shaping (:meth:`compute_dense_reward`); ``normalized_dense`` divides it by 10.

    **Sample video:** the 3-prong peg, the Panda, zero error, seed 1, the motion tracker (``mani-assembly demos
    videos``).

    .. raw:: html

        <video controls width="512" src="docs/videos/FMBPegInsert-v1.mp4"></video>
    """

    _sample_video_link = "docs/videos/FMBPegInsert-v1.mp4"  # relative to the repository root
    TASK_ID = "FMBPegInsert-v1"
    HELD_NAME = "peg"

    def __init__(
        self,
        *args,
        peg: str = "all",
        robot_uids: str = "panda",
        preset: str = FMB_PRESET,
        clearance: float | None = None,
        chamfer: float | None = None,
        board_position_low: tuple[float, float, float] = (0.45, -0.15, 0.15),
        board_position_high: tuple[float, float, float] = (0.60, 0.15, 0.30),
        board_tilt_deg: tuple[float, float] = (0.0, 90.0),
        board_azimuth_deg: tuple[float, float] = (-45.0, 45.0),
        board_roll_deg: float = 45.0,
        admittance=DEFAULT_ADMITTANCE,
        reconfiguration_freq: int | None = None,
        **kwargs,
    ):
        """Task knobs (the insertion knobs, ``grasp_angle_deg``, ``pose_noise_pos``, ``pose_noise_rot_deg``,
        ``pre_insertion_range``, ``action_pos_scale``, ``action_rot_scale``, ``reset_mode``, ``noise_mode``,
        ``guided_lower_bound``, ``command_lead``, ``sim_freq``, ``control_freq``, are those of :class:`InsertionEnv`).

        ``preset`` names the board geometry (``fmb.PRESETS``: ``hard``, 0.5 mm and a sharp edge; ``paper``, 0.5 mm
        and a 2 mm lead-in chamfer); ``clearance`` and ``chamfer`` (metres) override its values, and ``preset`` then
        reads ``custom``."""
        if peg != "all" and peg not in PEG_NAMES:
            raise ValueError(f"peg {peg!r} is not one of: {', '.join(PEG_NAMES)}, or 'all'")
        if preset not in PRESETS:
            raise ValueError(f"preset {preset!r} is not one of: {', '.join(PRESETS)}")
        board = PRESETS[preset]
        clearance = board.clearance_mm * 1e-3 if clearance is None else float(clearance)
        chamfer = board.chamfer_mm * 1e-3 if chamfer is None else float(chamfer)
        if clearance <= 0:
            raise ValueError(f"clearance must be positive (metres per side), got {clearance}")
        if chamfer < 0:
            raise ValueError(f"chamfer must be >= 0 (metres), got {chamfer}")
        custom = (clearance, chamfer) != (board.clearance_mm * 1e-3, board.chamfer_mm * 1e-3)
        self.preset = "custom" if custom else preset
        self.peg_choice = peg
        self.clearance, self.chamfer = clearance, chamfer
        self.board_position_low = np.asarray(board_position_low, dtype=np.float64)
        self.board_position_high = np.asarray(board_position_high, dtype=np.float64)
        self.board_tilt = np.deg2rad(board_tilt_deg)
        self.board_azimuth = np.deg2rad(board_azimuth_deg)
        self.board_roll = np.deg2rad(board_roll_deg)
        if reconfiguration_freq is None:
            reconfiguration_freq = 1 if peg == "all" else 0
        super().__init__(
            *args, robot_uids=robot_uids, admittance=admittance, reconfiguration_freq=reconfiguration_freq, **kwargs
        )

    @property
    def _default_human_render_camera_configs(self):
        # framed on the board workspace (x 0.45-0.6, y +-0.15, z 0.15-0.3) and the hand above it
        pose = sapien_utils.look_at(eye=[0.95, -0.42, 0.5], target=[0.5, 0.0, 0.27])
        return CameraConfig("render_camera", pose=pose, width=512, height=384, fov=0.75, near=0.01, far=10)

    # ------------------------------------------------------------------ loading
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
            asset = load_fmb_asset(name, self.clearance, self.chamfer)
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
        self.held_part = Actor.merge(pegs, "peg") if len(pegs) > 1 else pegs[0]
        self.board = Actor.merge(boards, "board") if len(boards) > 1 else boards[0]
        self._attach_held_part()
        self._set_collision_filters(pegs)
        # per-env constants of the loaded pegs (metres)
        meta = [self._assets[n].meta for n in names]
        self.goal_depth = torch.tensor([m["goal_depth"] for m in meta], device=self.device)
        self.grasp_height = torch.tensor([m["grasp_height"] for m in meta], device=self.device)
        self.peg_half_width = torch.tensor([0.5 * m["width_x"] for m in meta], device=self.device)
        self.insertion.success_depth[:] = SUCCESS_DEPTH
        self.insertion.success_lateral[:] = SUCCESS_LATERAL
        self.board_pose = torch.zeros((self.num_envs, 7), device=self.device)

    @property
    def peg(self) -> Actor:
        """The held part of the peg task (alias of ``held_part``)."""
        return self.held_part

    def peg_velocity(self) -> torch.Tensor:
        """Alias of :meth:`held_part_velocity` for the peg task."""
        return self.held_part_velocity()

    def finger_half_width(self) -> torch.Tensor:
        return self.peg_half_width

    # ------------------------------------------------------------------ episodes
    def _sample_board_pose(self, rng: np.random.Generator) -> np.ndarray:
        return tilted_placement(
            rng, self.board_position_low, self.board_position_high, self.board_tilt, self.board_azimuth, self.board_roll
        )

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        seeds = [int(self._episode_seed[int(i)]) for i in env_idx.tolist()]
        draws = self.draw_grasp_noise_and_path(seeds, options)
        if "grasp" in options:  # explicit nominal grasp: the tool frame in the peg frame [x, y, z, qw, qx, qy, qz]
            grasp_tcp_in_peg = np.broadcast_to(np.asarray(options["grasp"], dtype=np.float64), (b, 7)).copy()
        else:
            grasp_tcp_in_peg = self._nominal_grasps(env_idx, draws["grasp_rot"])
        given = options.get("board_pose")
        start_qpos = None
        if given is not None:
            board = np.broadcast_to(np.asarray(given, dtype=np.float64).reshape(-1, 7), (b, 7)).copy()
            board[:, 3:] /= np.linalg.norm(board[:, 3:], axis=1, keepdims=True)
        else:
            picks = [
                self._sample_reachable_board(s, episode_rng(s, PLACEMENT), g, p)
                for s, g, p in zip(seeds, grasp_tcp_in_peg, draws["pre"])
            ]
            board = np.stack([d[0] for d in picks])
            start_qpos = picks[0][1] if b == 1 else None
        board_t = torch.as_tensor(board, dtype=torch.float32, device=self.device)
        self.board.set_pose(Pose.create_from_pq(board_t[:, :3], board_t[:, 3:]))
        self.board_pose[env_idx] = board_t
        up = quaternion_apply(board_t[:, 3:], torch.tensor([0.0, 0.0, 1.0], device=self.device).expand(b, 3))
        depth = self.goal_depth[env_idx]
        goal = torch.cat([board_t[:, :3] - up * depth[:, None], board_t[:, 3:]], dim=1)

        def replan():  # an explicit board pose: plan here, and say so if the arm cannot follow
            qpos, why = self._plan_arm_path(board[0], grasp_tcp_in_peg[0], float(draws["pre"][0]))
            if qpos is None:
                logger.warning(f"FMBPegInsert-v1: the {self.robot_uids} cannot follow the path ({why})")
            return qpos

        self.set_task_instance(
            env_idx,
            goal.cpu().numpy(),
            (-up).cpu().numpy(),
            depth.cpu().numpy(),
            grasp_tcp_in_peg,
            draws,
            self.peg_half_width[env_idx],
            start_qpos=start_qpos,
            replan=replan,
        )

    def _sample_reachable_board(
        self, seed: int, rng: np.random.Generator, grasp: np.ndarray, pre: float
    ) -> tuple[np.ndarray, torch.Tensor | None]:
        """Draw board poses from the board's own stream until the arm can follow the whole path (CPU arms): the
        board pose and the arm's joint positions at the path's start (``ArmDriver.redraw_until_reachable``)."""
        return self.arm.redraw_until_reachable(
            lambda: self._sample_board_pose(rng),
            lambda board: self._plan_arm_path(board, grasp, pre),
            MAX_BOARD_DRAWS,
            self.num_envs != 1,
            f"FMBPegInsert-v1: no reachable board pose (seed {seed}); narrow board_position_low/high or board_tilt_deg",
        )

    def _plan_arm_path(self, board: np.ndarray, grasp: np.ndarray, pre: float) -> tuple[torch.Tensor | None, str]:
        """Can the arm track the straight path from ``pre`` above the hole to the inserted pose? (``plan_path``)"""
        t = torch.as_tensor(np.stack([board, grasp]), dtype=torch.float32, device=self.device)
        board_pose, tcp_in_peg = Pose.create(t[:1]), Pose.create(t[1:])
        up = quaternion_apply(board_pose.q, torch.tensor([[0.0, 0.0, 1.0]], device=self.device))
        offsets = np.linspace(float(pre), -float(self.goal_depth[0]), REACH_WAYPOINTS)
        tcps = [Pose.create_from_pq(board_pose.p + up * float(o), board_pose.q) * tcp_in_peg for o in offsets]
        centre = torch.tensor([0.0, 0.0, -BOARD_HALF_EXTENT[2]])
        return self.arm.plan_path(tcps, [ObstacleBox("board", board_pose.raw_pose, centre, BOARD_HALF_EXTENT)])

    def _nominal_grasps(self, env_idx: torch.Tensor, grasp_rot: np.ndarray) -> np.ndarray:
        """Top-down grasp at the grasp height (tool z along -peg z, fingers closing along peg x), then rotated."""
        base_q = np.array([0.0, 1.0, 0.0, 0.0])  # rotation of pi about x: tool z = -peg z
        out = np.zeros((len(env_idx), 7))
        heights = self.grasp_height[env_idx].cpu().numpy()
        for k in range(len(env_idx)):
            q = quaternion_multiply(torch.as_tensor(quat_from_axis_angle(grasp_rot[k])), torch.as_tensor(base_q))
            out[k] = np.concatenate([[0.0, 0.0, heights[k]], q.numpy()])
        return out

    # ------------------------------------------------------------------ measurements of the peg task
    def peg_tip_in_board(self) -> torch.Tensor:
        """The peg tip (peg frame origin) in the board frame, ``(num_envs, 3)``."""
        return (Pose.create(self.board_pose).inv() * self.held_part.pose).p

    def reset(self, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        info.update(board_pose=self.board_pose.clone(), peg=list(self.peg_names))
        return obs, info
