"""Stuck detection: too little progress along the planned path over a window of control steps, short of the goal.

The hybrid controller (motion tracking -> RL policy -> motion tracking) switches on this signal. Progress is a scalar
per environment that grows towards the goal, for example the arc length (m) travelled along the planned path, or
the insertion depth along the insertion frame's -z axis. An environment is stuck at step ``t`` when

    progress[t] - progress[t - window_steps] < min_progress   and   not at_goal[t],

which needs ``window_steps`` updates since its last reset (before that it is never stuck). Going backwards counts as
no progress. The state is explicit (two tensors) and batched; reset the environments that were reset or that
changed controller, so that a fresh window starts.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["StuckConfig", "StuckDetector"]


@dataclass(frozen=True)
class StuckConfig:
    """When to call an environment stuck. Defaults: less than 2 mm in 10 control steps (0.5 s at 20 Hz)."""

    window_steps: int = 10
    """N: the number of control steps over which progress is measured."""
    min_progress: float = 0.002
    """Progress (in the unit of the progress signal, metres for arc length) needed over the window."""

    def __post_init__(self) -> None:
        if not (isinstance(self.window_steps, int) and self.window_steps >= 1):
            raise ValueError(f"StuckConfig.window_steps must be an int >= 1, got {self.window_steps!r}")
        if not self.min_progress > 0:
            raise ValueError(f"StuckConfig.min_progress must be > 0, got {self.min_progress}")


class StuckDetector:
    """Batched stuck detector over ``num_envs`` environments.

    ``history`` ``(B, N)`` is a ring buffer of the last N progress values (slot ``steps % N`` holds the oldest);
    ``steps`` ``(B,)`` counts the updates since each environment's last reset.
    """

    def __init__(
        self,
        num_envs: int,
        cfg: StuckConfig | None = None,
        device: torch.device | str | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        self.cfg = cfg if cfg is not None else StuckConfig()
        self.history = torch.zeros(num_envs, self.cfg.window_steps, device=device, dtype=dtype)
        self.steps = torch.zeros(num_envs, device=device, dtype=torch.long)

    def reset(self, env_idx: torch.Tensor | None = None) -> None:
        """Forget the history of ``env_idx`` (indices or a boolean mask; all environments if None)."""
        if env_idx is None:
            self.history.zero_()
            self.steps.zero_()
        else:
            self.history[env_idx] = 0
            self.steps[env_idx] = 0

    def update(self, progress: torch.Tensor, at_goal: torch.Tensor) -> torch.Tensor:
        """Record this control step's ``progress`` ``(B,)``; return ``stuck`` ``(B,)`` bool.

        ``at_goal`` ``(B,)`` bool: environments at the goal are never stuck (their history is still recorded).
        """
        n_envs, window = self.history.shape
        if progress.shape != (n_envs,) or at_goal.shape != (n_envs,):
            raise ValueError(
                f"progress and at_goal must have shape ({n_envs},), got {tuple(progress.shape)}, {tuple(at_goal.shape)}"
            )
        progress = progress.to(self.history.dtype)
        rows = torch.arange(n_envs, device=self.history.device)
        slot = self.steps % window
        # The value `window` updates ago sits in the slot about to be overwritten.
        past = self.history[rows, slot]
        full = self.steps >= window
        stuck = full & (progress - past < self.cfg.min_progress) & ~at_goal.to(torch.bool)
        self.history[rows, slot] = progress
        self.steps += 1
        return stuck
