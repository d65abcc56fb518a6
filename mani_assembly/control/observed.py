"""What a controller may read of an insertion task: the plan, the believed poses and its own command.

Controllers (the motion tracker, the hybrid switch, the scripted floors) are handed an :class:`ObservedInsertion`,
never the env. It holds no true pose of the held part and nothing computed from one (depth, lateral offset,
success): those are the simulator's, and the env reports them in ``info`` for evaluation only, as ManiSkill's
``info`` does. What the view gives:

- the plan: the straight path, the insertion axis, the joint's entry and the goal pose, the planned grasp;
- the believed pose, the tool pose through the planned grasp (where a real controller thinks the part is);
- the commanded pose that actions are deltas of, and the action scales.

A learned policy reads its observation instead (:mod:`mani_assembly.wrappers`), which the env builds from the
observed pose of ``noise_mode`` (the true pose under ``in_hand``, the believed one under ``hidden``).
"""

from __future__ import annotations

import torch
from mani_skill.utils.structs.pose import Pose


class ObservedInsertion:
    """The observable side of an :class:`~mani_assembly.envs.insertion.interface.InsertionTask` (see the module
    docstring). All tensors are ``(num_envs, ...)`` on ``device``, poses ``[x, y, z, qw, qx, qy, qz]`` in the world."""

    __slots__ = ("_task",)

    def __init__(self, env):
        self._task = env.unwrapped

    @property
    def num_envs(self) -> int:
        return self._task.num_envs

    @property
    def device(self) -> torch.device:
        return self._task.device

    @property
    def action_pos_scale(self) -> float:
        return self._task.action_pos_scale

    @property
    def action_rot_scale(self) -> float:
        return self._task.action_rot_scale

    # ------------------------------------------------------------------ the plan
    @property
    def path_poses(self) -> torch.Tensor:
        """``(B, K, 7)``: the planned straight path of the held part's reference frame, start to goal."""
        return self._task.path_poses

    @property
    def insertion_axis(self) -> torch.Tensor:
        """``(B, 3)`` unit: the planned direction of insertion."""
        return self._task.insertion_axis

    @property
    def entry(self) -> torch.Tensor:
        """``(B, 3)``: where the reference point enters the joint on the planned path (depth 0)."""
        return self._task.entry

    @property
    def goal_pose(self) -> torch.Tensor:
        """``(B, 7)``: the planned pose of the reference frame when inserted."""
        return self._task.goal_pose

    @property
    def nominal_grasp(self) -> torch.Tensor:
        """``(B, 7)``: the held part in the tool frame as planned."""
        return self._task.nominal_grasp

    # ------------------------------------------------------------------ belief and command
    def believed_object_pose(self) -> Pose:
        """The tool pose composed with the planned grasp: where the controller thinks the part is."""
        return self._task.believed_object_pose()

    def command_reference(self) -> Pose:
        """The pose that actions are deltas of (the commanded pose under admittance, else the believed pose)."""
        return self._task.command_reference()

    def believed_depth(self) -> torch.Tensor:
        """``(B,)`` m: how far the believed reference point is past the joint's entry along the planned axis."""
        return ((self.believed_object_pose().p - self.entry) * self.insertion_axis).sum(dim=1)


def observed(env) -> ObservedInsertion:
    """``env``'s observable view (an env, a wrapper of one, or a view already)."""
    return env if isinstance(env, ObservedInsertion) else ObservedInsertion(env)
