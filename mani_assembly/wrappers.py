"""Observation/action wrappers over insertion tasks: the SE(3)-equivariant one and its world-frame ablation.

Both wrap an insertion task (:class:`~mani_assembly.envs.insertion.interface.InsertionTask`: ``FMBPegInsert-v1``,
``AssemblyStep-v1``), whose actions are object delta poses in the world frame.

- :class:`EquivariantWrapper`: observation = the part's pose (position + 6D rotation) and twist in the insertion
  frame of :mod:`mani_assembly.frames` (15 numbers); no goal, it is the origin. Action = a delta pose of the part in
  that frame, rotated into the world. Everything the policy sees and does is then the same for every placement of
  the task in SE(3).
- :class:`GlobalWrapper`: the ablation: world-frame pose and twist plus the world-frame goal (24 numbers),
  world-frame delta actions.

Both clip each 3-vector of the action (translation, rotation) to the unit ball before use, so that rotating an
action never meets the env's per-component box clip and equivariance holds exactly, saturation included.

Gravity: the held part is weightless and the robot's own weight is compensated (see ``FMBPegInsert-v1``), so no
world direction is special and the equivariance of the dynamics is exact up to the robot's kinematics.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from mani_assembly.frames import (
    frame_delta_to_world_delta,
    insertion_frame,
    invert_pose,
    rotation_6d,
    world_to_frame_pose,
    world_to_frame_twist,
)


def clip_to_unit_balls(action: torch.Tensor) -> torch.Tensor:
    """Scale the translation and rotation halves of ``(B, 6)`` actions into the unit ball, separately."""
    parts = action.reshape(-1, 2, 3)
    norm = torch.linalg.vector_norm(parts, dim=-1, keepdim=True).clamp(min=1.0)
    return (parts / norm).reshape(-1, 6)


def _pose_features(pose: torch.Tensor) -> torch.Tensor:
    return torch.cat([pose[:, :3], rotation_6d(pose[:, 3:])], dim=1)


class _InsertionWrapper(gym.Wrapper):
    obs_dim: int

    def __init__(self, env: gym.Env):
        super().__init__(env)
        base = env.unwrapped
        batch = (base.num_envs,) if base.num_envs > 1 else (1,)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(*batch, self.obs_dim), dtype=np.float32)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(self.obs_dim,), dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(*batch, 6), dtype=np.float32)

    @property
    def base(self):
        return self.env.unwrapped

    def reset(self, *, seed=None, options=None):
        _, info = self.env.reset(seed=seed, options=options)
        self._on_reset()
        return self.observation(), info

    def step(self, action):
        action = torch.as_tensor(np.asarray(action) if not isinstance(action, torch.Tensor) else action)
        action = action.to(device=self.base.device, dtype=torch.float32).reshape(-1, 6)
        if not torch.isfinite(action).all():
            raise ValueError("action has NaN or inf entries; the sim was not stepped")
        _, reward, terminated, truncated, info = self.env.step(self.to_world_action(clip_to_unit_balls(action)))
        return self.observation(), reward, terminated, truncated, info

    def _on_reset(self) -> None:
        pass

    def observation(self) -> torch.Tensor:
        raise NotImplementedError

    def to_world_action(self, action: torch.Tensor) -> torch.Tensor:
        """A wrapper action (this wrapper's axes) as the env's world-frame object delta."""
        raise NotImplementedError

    def to_wrapper_action(self, world_action: torch.Tensor) -> torch.Tensor:
        """The inverse of :meth:`to_world_action`."""
        raise NotImplementedError


class EquivariantWrapper(_InsertionWrapper):
    """Observations and actions in the insertion frame (see the module docstring). The frame is built at reset, and
    again at every observation where the env's goal moves during an insertion (``goal_moves``: ``Assembly-v1``'s
    joint moves with the sub-assembly), so the part is always observed against the goal it is measured against."""

    obs_dim = 15

    def _on_reset(self) -> None:
        base = self.base
        self.frame = insertion_frame(base.insertion_axis, base.goal_pose)

    def observation(self) -> torch.Tensor:
        base = self.base
        if getattr(base, "goal_moves", False):
            self._on_reset()
        pose = world_to_frame_pose(self.frame, base.observed_held_pose())
        twist = world_to_frame_twist(self.frame, base.held_part_velocity())
        return torch.cat([_pose_features(pose), twist], dim=1).float()

    def to_world_action(self, action: torch.Tensor) -> torch.Tensor:
        return frame_delta_to_world_delta(self.frame, action)

    def to_wrapper_action(self, world_action: torch.Tensor) -> torch.Tensor:
        return frame_delta_to_world_delta(invert_pose(self.frame), world_action)


class GlobalWrapper(_InsertionWrapper):
    """World-frame observations with the goal, world-frame actions: the ablation of :class:`EquivariantWrapper`."""

    obs_dim = 24

    def observation(self) -> torch.Tensor:
        base = self.base
        pose = base.observed_held_pose()
        return torch.cat(
            [_pose_features(pose), base.held_part_velocity(), _pose_features(base.goal_pose)], dim=1
        ).float()

    def to_world_action(self, action: torch.Tensor) -> torch.Tensor:
        return action

    def to_wrapper_action(self, world_action: torch.Tensor) -> torch.Tensor:
        return world_action
