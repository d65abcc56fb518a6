"""Hybrid control: motion tracking by default, the learned policy when tracking is stuck (paper, section 3.4).

Control starts with the :class:`MotionTracker`. When progress along the planned path stalls short of the goal
(:class:`StuckDetector`), the policy takes over to do the alignment; once the part is aligned (its *believed*
depth inside the joint reaches ``aligned_depth``) control goes back to motion tracking for the rest of the path.
Every quantity the switch reads is observable (:class:`~mani_assembly.control.observed.ObservedInsertion`): the
believed progress and depth, never the true pose of the part. The policy is any
callable ``equivariant observation (B, 15) -> equivariant action (B, 6)``; the controller is independent of the peg
task and works on any env that the :class:`EquivariantWrapper` and the tracker accept.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from mani_assembly.control.motion_tracking import MotionTracker, path_progress
from mani_assembly.control.observed import observed
from mani_assembly.control.stuck import StuckConfig, StuckDetector
from mani_assembly.wrappers import EquivariantWrapper, clip_to_unit_balls

TRACKING, POLICY = 0, 1


class HybridController:
    """``controller(wrapped_env, obs) -> action (B, 6)`` for ``wrapped_env.step``; ``reset()`` at episode start.

    ``mode`` (B,) holds ``TRACKING`` or ``POLICY`` per env; ``switches`` counts hand-overs, for evaluation reports.
    """

    def __init__(
        self,
        policy: Callable[[torch.Tensor], torch.Tensor],
        tracker: MotionTracker | None = None,
        stuck: StuckConfig | None = None,
        aligned_depth: float = 0.01,
    ):
        self.policy = policy
        self.tracker = tracker or MotionTracker()
        self.stuck_config = stuck or StuckConfig()
        self.aligned_depth = aligned_depth
        self.detector: StuckDetector | None = None
        self.mode: torch.Tensor | None = None
        self.switches = 0

    def reset(self, seed: int | None = None) -> None:
        self.tracker.reset()
        self.detector, self.mode, self.switches = None, None, 0

    def __call__(self, env: EquivariantWrapper, obs: torch.Tensor) -> torch.Tensor:
        view = observed(env)
        n = view.num_envs
        if self.detector is None:
            self.detector = StuckDetector(n, self.stuck_config, device=view.device)
            self.mode = torch.full((n,), TRACKING, dtype=torch.long, device=view.device)
        progress, length = path_progress(view.path_poses, view.believed_object_pose().p)
        depth = view.believed_depth()
        at_goal = progress >= length - 1e-3
        stuck = self.detector.update(progress, at_goal)
        to_policy = (self.mode == TRACKING) & stuck
        to_tracking = (self.mode == POLICY) & (depth >= self.aligned_depth)
        if bool((to_policy | to_tracking).any()):
            self.switches += int((to_policy | to_tracking).sum())
            self.mode = torch.where(to_policy, POLICY, torch.where(to_tracking, TRACKING, self.mode))
            self.detector.reset(to_policy | to_tracking)
            if bool(to_tracking.any()):
                self.tracker.reset()
        tracking_action = env.to_wrapper_action(self.tracker(view))
        policy_action = clip_to_unit_balls(self.policy(obs).reshape(n, 6).to(view.device))
        return torch.where((self.mode == POLICY)[:, None], policy_action, tracking_action)
