"""The motion tracker's stall detection (what turns its contact mode on) counts only a part that lags a target the
tracker pushed ahead: not the first call's target, which no command has asked the part to follow yet, nor a target
held at the alignment zone, which the part slows down to reach in free space. Both used to turn the contact mode on
before any contact, and whole zero-error assemblies then jammed at the entry 5-7 mm off the axis (the drone 0/5, the
toy car 0/5: docs/assembly.md). A part blocked past the entry still stalls."""

from __future__ import annotations

import torch
from mani_skill.utils.structs.pose import Pose

from mani_assembly.control.motion_tracking import MotionTracker, MotionTrackerConfig
from mani_assembly.evaluation.rollout import assembly_tracking

LENGTH = 0.04  # a straight path along world +z, the part's orientation the identity


class FakeTask:
    """What the tracker reads of an insertion (``ObservedInsertion``), with the believed part placed by the test."""

    action_pos_scale, action_rot_scale, num_envs, device = 0.01, 0.1, 1, torch.device("cpu")

    def __init__(self):
        start = torch.tensor([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
        end = start.clone()
        end[2] = LENGTH
        self.path_poses = torch.stack([start, end])[None]
        self.place(0.0)

    @property
    def unwrapped(self):
        return self

    def place(self, progress_m: float, lateral_m: float = 0.0) -> None:
        self.pose = Pose.create_from_pq(torch.tensor([[lateral_m, 0.0, progress_m]]), torch.tensor([[1.0, 0, 0, 0]]))

    def believed_object_pose(self) -> Pose:
        return self.pose

    def command_reference(self) -> Pose:
        return self.pose


def test_the_alignment_hold_is_no_stall():
    task, tracker = FakeTask(), MotionTracker(assembly_tracking())
    progress = 0.0023
    for _ in range(12):  # 1 mm off the path's line, closing on the held target by less than 0.5 mm a step
        task.place(progress, lateral_m=0.001)
        action = tracker(task)
        assert not bool(tracker._complying[0])
        assert float(action[0, 0]) < 0.0  # still pulled back onto the path's line
        progress += 0.3 * (0.004 - progress)


def test_the_first_call_is_no_stall_and_a_blocked_part_still_is():
    task, tracker = FakeTask(), MotionTracker(MotionTrackerConfig())
    task.place(-0.0017)  # arrived behind the path's start, and lags the first command by a control step
    for _ in range(2):
        tracker(task)
    assert not bool(tracker._complying[0])
    depth = -0.0017
    for _ in range(4):  # then follows at 3 mm a step
        depth += 0.003
        task.place(depth)
        tracker(task)
    assert not bool(tracker._complying[0])
    for _ in range(MotionTrackerConfig().stall_steps):  # and is blocked: the target leads, the part does not move
        tracker(task)
    assert bool(tracker._complying[0])
