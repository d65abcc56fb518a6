"""What wrappers, controllers, the reset curriculum and evaluation may rely on in an insertion task: written once.

``FMBPegInsert-v1`` and ``AssemblyStep-v1`` implement it (through :class:`~mani_assembly.envs.insertion.env.
InsertionEnv`); so does each insertion of ``Assembly-v1``. Everything is batched: ``(num_envs, ...)`` tensors on
``device``; poses are ``[x, y, z, qw, qx, qy, qz]`` in the world frame (metres).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import torch
from mani_skill.utils.structs.pose import Pose


@runtime_checkable
class InsertionTask(Protocol):
    num_envs: int
    device: torch.device
    held_part: Any
    """The actor the robot holds (``.pose`` is its reference frame: the point where it meets the joint)."""
    agent: Any
    """ManiSkill agent; ``agent.tcp.pose`` is the tool frame."""
    action_pos_scale: float
    """Metres per unit of an action's translation half (actions are object delta poses in ``[-1, 1]^6``)."""
    action_rot_scale: float
    """Radians per unit of an action's rotation half (axis-angle, world frame)."""

    @property
    def goal_pose(self) -> torch.Tensor:
        """``(B, 7)``: the held part's reference frame when inserted."""
        ...

    @property
    def insertion_axis(self) -> torch.Tensor:
        """``(B, 3)`` unit: the direction the held part moves to insert."""
        ...

    @property
    def path_poses(self) -> torch.Tensor:
        """``(B, K, 7)``: the planned straight path of the reference frame, start to goal."""
        ...

    @property
    def nominal_grasp(self) -> torch.Tensor:
        """``(B, 7)``: the held part in the tool frame as planned (the controller's belief)."""
        ...

    def believed_object_pose(self) -> Pose:
        """The tool pose composed with the nominal grasp."""
        ...

    def command_reference(self) -> Pose:
        """The pose that actions are deltas of."""
        ...

    def held_part_velocity(self) -> torch.Tensor:
        """``(B, 6)``: linear and angular velocity of the held part (world), from pose differences."""
        ...

    def evaluate(self) -> dict[str, torch.Tensor]:
        """At least ``success``, ``depth`` (m past the joint's entry along the axis) and ``lateral`` (m off it)."""
        ...
