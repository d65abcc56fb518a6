"""``InsertionEnv``: the ManiSkill ``BaseEnv`` wiring shared by the single-insertion tasks.

A task subclass loads its scene (it must set ``self.held_part``, the actor the robot holds, whose frame is the part's
reference frame) and draws its instances in ``_initialize_episode``, handing each to :meth:`set_task_instance`.
Everything else, the action path (object delta -> admittance -> tool target -> joint targets), the rigid grasp,
success, observations and rewards, lives in :class:`~mani_assembly.envs.insertion.core.InsertionCore` and
:class:`~mani_assembly.envs.insertion.arms.ArmDriver`, and is wired here once.

What wrappers and controllers may rely on is :class:`~mani_assembly.envs.insertion.interface.InsertionTask`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import sapien
import torch
from gymnasium import spaces
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.pose import Pose

import mani_assembly.agents  # noqa: F401  (registers the xarm7 agent)
from mani_assembly.control.admittance import AdmittanceConfig, check_admittance_stability
from mani_assembly.envs.insertion.arms import ArmDriver, control_mode_for
from mani_assembly.envs.insertion.core import ActionConfig, InsertionCore
from mani_assembly.envs.insertion.interface import CoreViews
from mani_assembly.envs.insertion.sampling import (
    GRASP,
    NOISE,
    PATH,
    PRE_INSERTION_SAMPLINGS,
    START,
    draw_pre_insertion,
    episode_rng,
    random_rotation,
    random_translation,
)
from mani_assembly.protocol import DEFAULT_NOISE_MODE, POSE_NOISE, RESET_MODE, check_noise_mode
from mani_assembly.sim.attach import rigid_attach, set_gravity
from mani_assembly.sim.config import CONTROL_FREQ, SIM_FREQ, contact_sim_config
from mani_assembly.sim.contacts import contact_wrench

DEFAULT_ADMITTANCE = AdmittanceConfig()  # the paper's compliance layer is on unless admittance=None
# Collision filtering: the held part collides with the scene (and ground) but not with the robot holding it.
HELD_GROUP = 1 << 1
ROBOT_GROUP = 1 << 0
GUIDED_INSIDE_FRACTION = 0.5
"""A guided reset's path runs on into the joint, to this fraction of the success depth: the paper resets "randomly
along the planned assembly path", so that "the agent can be reset to positions already close to the goal". Starts
only above the entry gave a sparse reward no success to learn from (measured in ``docs/physics.md``)."""


def _is_gpu(kwargs: dict) -> bool:
    backend = kwargs.get("sim_backend", "auto")
    return backend not in ("cpu", "physx_cpu") and (backend != "auto" or kwargs.get("num_envs", 1) > 1)


def _check_pre_insertion(sampling: str, distance_range: tuple) -> None:
    if sampling not in PRE_INSERTION_SAMPLINGS:
        raise ValueError(f"pre_insertion_sampling {sampling!r} is not one of: {', '.join(PRE_INSERTION_SAMPLINGS)}")
    if sampling == "log_uniform" and not 0 < distance_range[0] <= distance_range[1]:
        raise ValueError(f"a log-uniform pre_insertion_range needs 0 < low <= high, got {distance_range}")


def _check_control_mode(task_id: str, robot_uids: str, kwargs: dict) -> None:
    """The tasks act in object space through the one control mode of ``robot_uids`` on this backend: ``kwargs``, the
    env's keyword arguments for BaseEnv, get it where they leave it out, and may not ask for another."""
    control_mode = control_mode_for(robot_uids, _is_gpu(kwargs))
    kwargs.setdefault("control_mode", control_mode)
    if kwargs["control_mode"] != control_mode:
        raise ValueError(
            f"{task_id} acts in object space through {control_mode!r} for {robot_uids}; "
            f"got control_mode={kwargs['control_mode']!r}"
        )


class InsertionEnv(CoreViews, BaseEnv):
    """Base of the single-insertion tasks (see the module docstring); not registered itself."""

    SUPPORTED_ROBOTS = ["panda", "floating_panda_gripper", "xarm7"]
    SUPPORTED_REWARD_MODES = ("sparse", "dense", "normalized_dense", "none")
    TASK_ID = "InsertionEnv"
    HELD_NAME = "part"  # observation keys: <name>_pose, <name>_vel
    agent: Any
    held_part: Actor

    def __init__(
        self,
        *args,
        robot_uids: str = "panda",
        grasp_angle_deg: float = 30.0,
        pose_noise_pos: float = POSE_NOISE["position_m"],
        pose_noise_rot_deg: float = POSE_NOISE["rotation_deg"],
        pre_insertion_range: tuple[float, float] = (0.05, 0.10),
        pre_insertion_sampling: str = "uniform",
        action_pos_scale: float = 0.01,
        action_rot_scale: float = 0.1,
        reset_mode: str = RESET_MODE,
        noise_mode: str = DEFAULT_NOISE_MODE,
        guided_lower_bound: float = 0.0,
        admittance: AdmittanceConfig | None = DEFAULT_ADMITTANCE,
        command_lead: float = 0.01,
        sim_freq: int = SIM_FREQ,
        control_freq: int = CONTROL_FREQ,
        reconfiguration_freq: int | None = 0,
        **kwargs,
    ):
        if robot_uids not in self.SUPPORTED_ROBOTS:
            raise ValueError(f"robot_uids {robot_uids!r} is not one of: {', '.join(self.SUPPORTED_ROBOTS)}")
        if reset_mode not in ("nominal", "guided"):
            raise ValueError(f"reset_mode {reset_mode!r} is not one of: nominal, guided")
        self.reset_mode = reset_mode
        self.noise_mode = check_noise_mode(noise_mode)
        self.guided_lower_bound = float(guided_lower_bound)
        self.grasp_angle = np.deg2rad(grasp_angle_deg)
        self.pose_noise_pos = float(pose_noise_pos)
        self.pose_noise_rot = np.deg2rad(pose_noise_rot_deg)
        self.pre_insertion_range = tuple(pre_insertion_range)
        _check_pre_insertion(pre_insertion_sampling, self.pre_insertion_range)
        self.pre_insertion_sampling = pre_insertion_sampling
        self.action_pos_scale = float(action_pos_scale)
        self.action_rot_scale = float(action_rot_scale)
        self.admittance = admittance if admittance is None or admittance.enabled else None
        self.command_lead = float(command_lead)
        self._sim_freq, self._control_freq = int(sim_freq), int(control_freq)
        self._actions = ActionConfig(self.action_pos_scale, self.action_rot_scale, self.admittance, self.command_lead)
        if self.admittance is not None:  # fail on an unstable admittance before building a scene
            check_admittance_stability(self.admittance, 1.0 / self._control_freq)
        _check_control_mode(self.TASK_ID, robot_uids, kwargs)
        # a reset without a seed draws a new instance, reproducibly from the first seed (ManiSkill's option)
        kwargs.setdefault("enhanced_determinism", True)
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

    # ------------------------------------------------------------------ loading
    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose())
        self.arm = ArmDriver(self.agent, self.robot_uids, self.device, self.gpu_sim_enabled)
        self.insertion = InsertionCore(
            self.num_envs, self.device, self._actions, self._control_freq, self._sim_freq, self.noise_mode
        )

    def _attach_held_part(self) -> None:
        """The rigid grasp: a lock from the tool frame to the held part (:func:`mani_assembly.sim.attach.rigid_attach`),
        re-posed at each reset. The held part is
        weightless (the paper assumes light parts in stable grasps) and the robot's weight is balanced by
        ManiSkill's passive-force compensation, so gravity biases the motion in no direction.
        """
        set_gravity(self.held_part, False)
        self.grasp_joint = rigid_attach(self.scene, self.agent.tcp, self.held_part)

    def _set_collision_filters(self, held_actors: list[Actor]) -> None:
        """Held part: in group 2, hits only what accepts group 2 (the scene, ground); the robot accepts group 1 only."""
        held_names = {a.name for a in held_actors} | {self.held_part.name}
        for actor in held_actors:
            for obj in actor._objs:
                for shape in obj.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent).collision_shapes:
                    g = shape.get_collision_groups()
                    shape.set_collision_groups([HELD_GROUP, HELD_GROUP, g[2], g[3]])
        for link in self.agent.robot.get_links():
            for obj in link._objs:
                for shape in obj.collision_shapes:
                    g = shape.get_collision_groups()
                    shape.set_collision_groups([g[0] | ROBOT_GROUP, ROBOT_GROUP, g[2], g[3]])
        for actor in self._scene_actors_for_filters():
            if actor.name in held_names:
                continue
            for obj in actor._objs:
                comp = obj.find_component_by_type(sapien.physx.PhysxRigidBaseComponent)
                for shape in comp.collision_shapes if comp is not None else []:
                    g = shape.get_collision_groups()
                    shape.set_collision_groups([g[0] | HELD_GROUP | ROBOT_GROUP, g[1] | HELD_GROUP | 1, g[2], g[3]])

    def _scene_actors_for_filters(self) -> list[Actor]:
        return list(self.scene.actors.values())

    # ------------------------------------------------------------------ episodes
    def draw_grasp_noise_and_path(self, seeds: list[int], options: dict) -> dict[str, np.ndarray]:
        """The per-seed draws every insertion task makes, each from its own stream (see ``sampling``):
        grasp rotation, in-hand error, pre-insertion distance and the start height on the path."""
        grasp_rot = np.stack([random_rotation(episode_rng(s, GRASP), self.grasp_angle) for s in seeds])
        noise = [episode_rng(s, NOISE) for s in seeds]
        noise_t = np.stack([random_translation(r, self.pose_noise_pos) for r in noise])
        noise_r = np.stack([random_rotation(r, self.pose_noise_rot) for r in noise])
        pre = np.array(
            [
                draw_pre_insertion(episode_rng(s, PATH), self.pre_insertion_range, self.pre_insertion_sampling)
                for s in seeds
            ]
        )
        # path-guided reset: the part starts on the path, from `inside` past the entry (negative height) to `pre`
        # before it, at a fraction uniform in [lower_bound, 1] of that stretch (see `GUIDED_INSIDE_FRACTION`)
        lower = float(options.get("guided_lower_bound", self.guided_lower_bound))
        if not 0.0 <= lower <= 1.0:
            raise ValueError(f"guided_lower_bound must be in [0, 1], got {lower}")
        if self.reset_mode == "guided":
            inside = GUIDED_INSIDE_FRACTION * float(self.insertion.success_depth.min())  # one depth per task
            fraction = np.array([episode_rng(s, START).uniform(lower, 1.0) for s in seeds])
            start_height = fraction * (pre + inside) - inside
        else:
            start_height = pre.copy()
        return dict(grasp_rot=grasp_rot, noise_t=noise_t, noise_r=noise_r, pre=pre, start_height=start_height)

    def set_task_instance(
        self,
        env_idx: torch.Tensor,
        goal_pose: np.ndarray,
        insertion_axis: np.ndarray,
        insertion_length: np.ndarray,
        tcp_in_part: np.ndarray,
        draws: dict[str, np.ndarray],
        finger_half_width: torch.Tensor,
        start_qpos: torch.Tensor | None = None,
        replan=None,
    ) -> None:
        """Hand the instance to the core, place the robot and the held part (numpy in, metres, wxyz)."""
        dev, f32 = self.device, torch.float32

        def t(x):
            return torch.as_tensor(np.asarray(x), dtype=f32, device=dev)

        tcp_target = self.insertion.set_instance(
            env_idx,
            t(goal_pose),
            t(insertion_axis),
            t(insertion_length),
            t(draws["pre"]),
            t(draws["start_height"]),
            t(tcp_in_part),
            t(draws["noise_t"]),
            t(draws["noise_r"]),
        )
        self.arm.place(env_idx, tcp_target, finger_half_width, start_qpos=start_qpos, replan=replan)
        true_grasp = self.insertion.true_grasp[env_idx]
        for k, i in enumerate(env_idx.tolist()):
            joint = self.grasp_joint._objs[i] if len(self.grasp_joint._objs) > 1 else self.grasp_joint._objs[0]
            joint.set_pose_in_parent(Pose.create(true_grasp[k : k + 1]).sp)
            joint.set_pose_in_child(sapien.Pose())
        tcp_now = tcp_target if self.gpu_sim_enabled else Pose.create(self.agent.tcp.pose.raw_pose[env_idx])
        part_pose = tcp_now * Pose.create(true_grasp)
        b = len(env_idx)
        self.held_part.set_pose(part_pose)
        self.held_part.set_linear_velocity(torch.zeros((b, 3), device=dev))
        self.held_part.set_angular_velocity(torch.zeros((b, 3), device=dev))
        self.insertion.reset_motion(env_idx, tcp_now, part_pose)

    # ------------------------------------------------------------------ actions
    def finger_half_width(self) -> torch.Tensor:
        """Half the finger opening per env (m) while holding the part; tasks override it."""
        raise NotImplementedError

    def _step_action(self, action):
        if action is not None:
            action = self.arm.tool_target_to_action(self.tool_target_of(action), self.finger_half_width())
        return super()._step_action(action)

    def step(self, action):
        """BaseEnv's step; from its physics to its end, the poses evaluate, observations and rewards read are read
        once (``CoreViews._sim_poses``: nothing moves a body there)."""
        self._sim_poses = None
        try:
            return super().step(action)
        finally:
            self._sim_poses = None

    def _after_control_step(self):
        if not self.gpu_sim_enabled:  # on the GPU the poses are fetched after this hook, so nothing is kept
            self._sim_poses = {}
        if self.insertion.admittance_state is not None:
            tcp = self._tool_pose()
            wrench = contact_wrench(self.scene, self.held_part, tcp.p, 1.0 / self._sim_freq)
            self.insertion.after_control_step(wrench, tcp)

    # ------------------------------------------------------------------ the interface (InsertionTask, CoreViews)
    def _insertion_tool(self):
        return self.agent.tcp

    # ------------------------------------------------------------------ evaluation, observations, rewards
    def evaluate(self) -> dict:
        return self.insertion.evaluate(self._held_raw_pose())

    def _get_obs_extra(self, info: dict):
        observed = self.observed_held_pose()
        return dict(
            tcp_pose=self._tool_pose().raw_pose,
            **{f"{self.HELD_NAME}_pose": observed, f"{self.HELD_NAME}_vel": self.insertion.velocity(observed)},
            goal_pose=self.goal_pose,
            insertion_axis=self.insertion_axis,
            nominal_grasp=self.nominal_grasp,
        )

    def compute_sparse_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return info["success"].float()

    def shaping_potential(self) -> torch.Tensor:
        """Potential in [0, 1] of the observed part pose relative to its joint (``InsertionCore.shaping_potential``):
        the shaping pays only for what the policy sees (under ``noise_mode="observation"`` the true pose is hidden)."""
        return self.insertion.shaping_potential(self.observed_held_pose())

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        """Success (10) plus potential-based shaping ``10 * (phi(s') - phi(s))`` (Ng et al. 1999, gamma ~ 1).

        Shaping by differences leaves the optimal policies of the sparse task unchanged and pays nothing for
        lingering, so the success termination is never worth postponing. Not the paper's reward (it trains on the
        sparse success alone); offered because sparse PPO needs far more samples than a CPU gives (docs/baselines).
        """
        return self.insertion.dense_reward(self.observed_held_pose(), info["success"])

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return self.compute_dense_reward(obs, action, info) / 10.0

    @property
    def _potential(self) -> torch.Tensor:
        return self.insertion.potential

    def reset(self, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        info.update(
            insertion_axis=self.insertion_axis.clone(),
            goal_pose=self.goal_pose.clone(),
            path=self.path_poses.clone(),
        )
        return obs, info
