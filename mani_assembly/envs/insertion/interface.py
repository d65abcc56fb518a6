"""What wrappers, controllers, the reset curriculum and evaluation may rely on in an insertion task: written once.

``FMBPegInsert-v1`` and ``AssemblyStep-v1`` implement it (through :class:`~mani_assembly.envs.insertion.env.
InsertionEnv`); so does each insertion of ``Assembly-v1``. Everything is batched: ``(num_envs, ...)`` tensors on
``device``; poses are ``[x, y, z, qw, qx, qy, qz]`` in the world frame (metres).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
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
    def entry(self) -> torch.Tensor:
        """``(B, 3)``: where the reference point enters the joint on the planned path (depth 0)."""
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

    def observed_held_pose(self) -> torch.Tensor:
        """``(B, 7)``: the held part's pose as a policy may observe it (``noise_mode``)."""
        ...

    def held_part_velocity(self) -> torch.Tensor:
        """``(B, 6)``: linear and angular velocity of the observed held part (world), from pose differences."""
        ...

    def evaluate(self) -> dict[str, torch.Tensor]:
        """At least ``success``, ``depth`` (m past the joint's entry along the axis) and ``lateral`` (m off it), from
        the true pose: privileged, for ``info`` and evaluation; controllers read
        :class:`~mani_assembly.control.observed.ObservedInsertion` instead."""
        ...


class CoreViews:
    """The :class:`InsertionTask` interface read off an env's insertion core (``self.insertion``, an
    :class:`~mani_assembly.envs.insertion.core.InsertionCore`), its ``held_part`` and the tool link that
    ``_insertion_tool()`` returns: written once for ``InsertionEnv`` and ``Assembly-v1``."""

    TASK_ID: str
    insertion: Any
    held_part: Any
    _sim_poses: dict | None = None
    """Poses read since the last physics step, while nothing can move the bodies (an env sets a dict from after the
    physics of a step to its end, see ``InsertionEnv.step``); None elsewhere: every read is then a fresh one."""

    def _insertion_tool(self) -> Any:
        raise NotImplementedError

    def _read(self, key: str, read):
        """``read()``, or its value from earlier in the same post-physics stretch of a step (``_sim_poses``)."""
        cache = self._sim_poses
        if cache is None:
            return read()
        if key not in cache:
            cache[key] = read()
        return cache[key]

    def _held_raw_pose(self) -> torch.Tensor:
        """``(B, 7)``: the held part's true pose, as the simulator reports it."""
        return self._read("held", lambda: self.held_part.pose.raw_pose)

    def _tool_pose(self) -> Pose:
        """The tool frame's pose, as the simulator reports it."""
        return self._read("tool", lambda: self._insertion_tool().pose)

    @property
    def goal_pose(self) -> torch.Tensor:
        return self.insertion.goal_pose

    @property
    def insertion_axis(self) -> torch.Tensor:
        return self.insertion.insertion_axis

    @property
    def path_poses(self) -> torch.Tensor:
        return self.insertion.path_poses

    @property
    def entry(self) -> torch.Tensor:
        return self.insertion.entry

    @property
    def nominal_grasp(self) -> torch.Tensor:
        return self.insertion.nominal_grasp

    @property
    def true_grasp(self) -> torch.Tensor:
        return self.insertion.true_grasp

    @property
    def start_height(self) -> torch.Tensor:
        return self.insertion.start_height

    @property
    def contact_wrench(self) -> torch.Tensor:
        return self.insertion.contact_wrench

    def believed_object_pose(self) -> Pose:
        """The tool pose composed with the *nominal* grasp: where the controller thinks the part is."""
        return self.insertion.believed_object_pose(self._tool_pose())

    def command_reference(self) -> Pose:
        """The pose actions are deltas of (the commanded pose under admittance, else the believed pose)."""
        return self.insertion.command_reference(self._tool_pose())

    def object_target(self, action: torch.Tensor) -> Pose:
        """The object pose an action asks for (see :meth:`InsertionCore.object_target`)."""
        return self.insertion.object_target(action, self._tool_pose())

    def observed_held_pose(self) -> torch.Tensor:
        """``(B, 7)``: the held part's pose as a policy observes it (the true pose under ``noise_mode="in_hand"``,
        the believed pose under ``"hidden"`` and ``"observation"``; see :meth:`InsertionCore.observed_pose`)."""
        return self._read("observed", lambda: self.insertion.observed_pose(self._held_raw_pose, self._tool_pose))

    def held_part_velocity(self) -> torch.Tensor:
        """Linear and angular velocity ``(B, 6)`` of the observed held part (world), from pose differences."""
        return self.insertion.velocity(self.observed_held_pose())

    def _before_control_step(self):
        """Remember the *observed* pose as the velocity reference (BaseEnv's hook, before each control step).

        The velocity is a difference of observed poses: a true pose here would put the observation error, divided
        by one control period, into the velocity the controllers see (0.1 m/s for 4 mm at 25 Hz)."""
        self.insertion.prev_pose = self.observed_held_pose().clone()

    def tool_target_of(self, action) -> Pose:
        """The tool-frame target of an env action (array-like, ``(B, 6)`` or ``(6,)``), clamped to ``[-1, 1]``;
        raises before any simulation step when an entry is NaN or inf."""
        action = torch.as_tensor(np.asarray(action) if not isinstance(action, torch.Tensor) else action)
        action = action.to(device=self.insertion.device, dtype=torch.float32).reshape(-1, 6)
        if not torch.isfinite(action).all():
            bad = (~torch.isfinite(action).all(dim=1)).nonzero().flatten().tolist()
            raise ValueError(f"{self.TASK_ID}: action has NaN or inf entries (envs {bad}); the sim was not stepped")
        return self.insertion.tool_target(action.clamp(-1.0, 1.0), self._tool_pose())
