"""Scripted motion tracking of a planned straight-line insertion path (no learning).

The tracker knows what a real controller knows: the planned path of the object and the *nominal* grasp, so it
believes the object is at ``tool pose * nominal grasp``. It moves a target along the path at a constant speed, never
more than ``max_lead`` ahead of the believed progress (so a blocked part is pushed with a bounded force, not wound
up), and commands the object delta that brings the commanded pose to the target. Once the part stalls in contact it
stops pulling it back onto the path's line and orientation and only pushes along the axis (the contact mode,
``comply_after_stall``). Works on any insertion task
(:class:`~mani_assembly.envs.insertion.interface.InsertionTask`), through what a controller may read of it
(:class:`~mani_assembly.control.observed.ObservedInsertion`): never the true pose of the part.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from mani_skill.utils.geometry.rotation_conversions import (
    axis_angle_to_quaternion,
    quaternion_invert,
    quaternion_multiply,
    quaternion_to_axis_angle,
)

from mani_assembly.control.observed import observed


@dataclass
class MotionTrackerConfig:
    speed: float = 0.003
    """Advance of the target along the path per control step (m)."""
    max_lead: float = 0.006
    """Largest distance the target may run ahead of the believed progress along the path (m)."""
    overshoot: float = 0.005
    """How far past the path's end the target goes, to keep pressing the part home (m)."""
    final_zone: float = 0.0
    """Within this distance of the path's end (m), the target advances at ``final_speed`` instead: a part that slides
    freely through its joint then arrives at its seat without passing it by a whole step (0: off)."""
    final_speed: float = 0.0005
    align_zone: float = 0.0
    """The target waits this far along the path (m) until the believed part is within ``align_lateral`` (m) of the
    path's line and ``align_angle`` (rad) of its orientation: align first, then enter (0: off). A part that arrives
    off its path (a grasp that closed differently from the plan) would otherwise reach the entry still converging."""
    align_lateral: float = 0.0002
    align_angle: float = 0.005
    align_patience: int = 20
    """Control steps the target waits for the alignment before it enters anyway (a steady offset never closes)."""
    comply_after_stall: bool = True
    """Once the believed progress stalls (contact), stop tracking the path's line and orientation: the target takes
    the believed part's lateral position and orientation, and leads it only along the axis (as before, at most
    ``max_lead`` ahead of the believed progress). This is a compliant position tracker's contact mode: it holds a
    push along the axis and lets the lateral and rotational axes give to the contact, so a lead-in and the hole's
    walls can slide and turn the part in (False: always track the path rigidly, through the admittance only;
    docs/physics.md, "A compliance that complies")."""
    comply_lateral: float = 0.005
    comply_angle: float = 0.1
    """In the contact mode the target gives way at most this far (m, rad) from the path's line and orientation: the
    in-hand error is bounded (4 mm / 4 deg in the benchmark), so a part turned or pushed further is not being led in
    but dragged off, by friction, and is held there."""
    comply_rotation_gain: float = 10.0
    """In the contact mode the target's orientation follows the believed one, which the contact has turned from the
    commanded one through the wrist's compliance, and takes that turn this many times over: 1 accommodates it as it
    comes; above 1 the part turns to the contact's moment as through a rotational stiffness this many times softer,
    while the wrist stays as stiff in free space. 10 makes the default wrist's 10 N m/rad the remote centre's
    ``K_t L^2`` = 500 N/m x (45 mm)^2 = 1.0 N m/rad in contact, the stiffness at which a push on the tip meets the
    same give through the part's turn as through its slide (docs/physics.md, "A compliance that complies")."""
    stall_progress: float = 0.0005
    """A control step whose believed progress is below this (m) while the target leads counts towards a stall; the
    target must be one the last command pushed ahead: not the first call's (no command has moved the part yet: it
    may start behind the path) nor one held by ``align_zone`` (the part slows as it closes on it, in free space)."""
    stall_steps: int = 2
    """Consecutive such steps that make a stall."""


def path_progress(path: torch.Tensor, position: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Progress (m from the start) of ``position (B, 3)`` projected on straight paths ``(B, K, 7)``, and length."""
    start, end = path[:, 0, :3], path[:, -1, :3]
    length = torch.linalg.norm(end - start, dim=1)
    direction = (end - start) / length[:, None].clamp(min=1e-9)
    return ((position - start) * direction).sum(dim=1), length


class MotionTracker:
    """Batched path follower: ``tracker(env) -> action (B, 6)`` in [-1, 1]; call ``reset()`` at episode start."""

    def __init__(self, config: MotionTrackerConfig | None = None):
        self.config = config or MotionTrackerConfig()
        self._target_s: torch.Tensor | None = None

    def reset(self, seed: int | None = None) -> None:
        self._target_s = None

    def __call__(self, env) -> torch.Tensor:
        cfg = self.config
        env = observed(env)
        path = env.path_poses
        believed = env.believed_object_pose()
        progress, length = path_progress(path, believed.p)
        start, end = path[:, 0, :3], path[:, -1, :3]
        direction = (end - start) / length[:, None].clamp(min=1e-9)
        if self._target_s is None or self._target_s.shape[0] != path.shape[0]:
            self._start(progress)
        if cfg.comply_after_stall:
            self._count_stall(progress)
        near_end = self._target_s >= length - cfg.final_zone if cfg.final_zone > 0 else torch.zeros_like(length).bool()
        advance = torch.where(near_end, torch.full_like(length, cfg.final_speed), torch.full_like(length, cfg.speed))
        if cfg.align_zone > 0:
            advance = self._wait_for_alignment(advance, believed, start, direction, progress, path[:, -1, 3:])
        else:
            self._pushed = torch.ones_like(self._pushed)
        self._target_s = torch.minimum(self._target_s + advance, progress + cfg.max_lead)
        self._target_s = torch.minimum(self._target_s, length + cfg.overshoot)
        target_p = start + direction * self._target_s[:, None]
        target_q = path[:, -1, 3:]
        reference = env.command_reference()  # the pose actions are deltas of (under admittance: the commanded one)
        if cfg.comply_after_stall:  # in contact: push along the axis from where the part is, let the rest give
            off_line = believed.p - start - direction * progress[:, None]
            target_p, target_q = self._comply(target_p, target_q, off_line, believed.q, reference.q)
        dp = (target_p - reference.p) / env.action_pos_scale
        drot = quaternion_to_axis_angle(quaternion_multiply(target_q, quaternion_invert(reference.q)))
        # translation and rotation each scaled down uniformly when they saturate, keeping their directions
        dr = drot / env.action_rot_scale
        dp = dp / dp.abs().amax(dim=1, keepdim=True).clamp(min=1.0)
        dr = dr / dr.abs().amax(dim=1, keepdim=True).clamp(min=1.0)
        return torch.cat([dp, dr], dim=1)

    def _start(self, progress: torch.Tensor) -> None:
        """A new episode (or batch): the target starts at the believed progress, nothing waited, stalled or pushed."""
        self._target_s = progress.clamp(min=0.0)
        self._waited = torch.zeros_like(progress, dtype=torch.long)
        self._last_progress = progress.clone()
        self._slow_steps = torch.zeros_like(progress, dtype=torch.long)
        self._complying = torch.zeros_like(progress, dtype=torch.bool)
        self._pushed = torch.zeros_like(progress, dtype=torch.bool)  # no target commanded yet

    def _count_stall(self, progress: torch.Tensor) -> None:
        """Count the slow steps of a pushed target; enough of them in a row switch to the contact mode for good.

        Only a target the last command pushed ahead makes a part that lags it stalled: the first call's target (the
        part may start behind the path) and one held for the alignment (the part slows as it closes on it, in free
        space) were never pushed."""
        cfg = self.config
        leading = self._pushed & (self._target_s > progress + cfg.stall_progress)
        slow = leading & (progress - self._last_progress < cfg.stall_progress)
        self._slow_steps = torch.where(slow, self._slow_steps + 1, torch.zeros_like(self._slow_steps))
        self._complying = self._complying | (self._slow_steps >= cfg.stall_steps)
        self._last_progress = progress.clone()

    def _wait_for_alignment(self, advance, believed, start, direction, progress, goal_q) -> torch.Tensor:
        """``advance`` held at ``align_zone`` while the believed part is off the path's line or orientation (at most
        ``align_patience`` steps); records which targets were pushed on."""
        cfg = self.config
        off = believed.p - start - direction * progress[:, None]
        turn = quaternion_to_axis_angle(quaternion_multiply(goal_q, quaternion_invert(believed.q)))
        aligned = (torch.linalg.norm(off, dim=1) <= cfg.align_lateral) & (
            torch.linalg.norm(turn, dim=1) <= cfg.align_angle
        )
        waiting = ~aligned & (self._target_s <= cfg.align_zone) & (self._target_s + advance > cfg.align_zone)
        self._waited = torch.where(waiting, self._waited + 1, self._waited)
        waiting = waiting & (self._waited <= cfg.align_patience)
        self._pushed = ~waiting
        return torch.where(waiting, (cfg.align_zone - self._target_s).clamp(min=0.0), advance)

    def _comply(self, target_p, target_q, off_line, believed_q, reference_q) -> tuple[torch.Tensor, torch.Tensor]:
        """The contact mode's target where complying: the believed part's offset ``off_line`` from the path's line and
        its turn from the target's orientation, each bounded (``comply_lateral``, ``comply_angle``)."""
        cfg = self.config
        off_line = off_line * (
            cfg.comply_lateral / torch.linalg.norm(off_line, dim=1, keepdim=True).clamp(min=1e-9)
        ).clamp(max=1.0)
        along = target_p + off_line
        turn = quaternion_to_axis_angle(quaternion_multiply(believed_q, quaternion_invert(target_q)))
        if cfg.comply_rotation_gain != 1.0:  # the wrist's give this step, taken gain times over
            give = quaternion_to_axis_angle(quaternion_multiply(believed_q, quaternion_invert(reference_q)))
            turn = turn + (cfg.comply_rotation_gain - 1.0) * give
        turn = turn * (cfg.comply_angle / torch.linalg.norm(turn, dim=1, keepdim=True).clamp(min=1e-9)).clamp(max=1.0)
        comply = self._complying[:, None]
        target_p = torch.where(comply, along, target_p)
        target_q = torch.where(comply, quaternion_multiply(axis_angle_to_quaternion(turn), target_q), target_q)
        return target_p, target_q


def track_until_success(env, max_steps: int = 100, config: MotionTrackerConfig | None = None) -> dict:
    """Drive an env that has just been reset with a fresh :class:`MotionTracker` until success or ``max_steps``
    control steps; returns the last step's ``info``."""
    tracker = MotionTracker(config)
    info: dict = {}
    for _ in range(max_steps):
        *_, info = env.step(tracker(env.unwrapped))
        if bool(info["success"][0]):
            break
    return info
