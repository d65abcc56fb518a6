"""The sanity floors: two scripted controllers that a valid benchmark must not let pass.

- :class:`BlindPush` reads no observation at all: every control step it commands a 1 cm push of the held part along
  the planned insertion axis, with no rotation. Under a protocol whose error lives only in what is observed, it
  inserts almost every time (0.975 on the pegs), which is how such a protocol shows itself broken.
- :class:`RandomActions`: uniform actions in ``[-1, 1]^6``, drawn from a generator seeded by the episode's seed, so
  an episode is the same whenever it is re-run.

Both act on an :class:`~mani_assembly.control.observed.ObservedInsertion` (or anything :func:`observed` accepts)
and return world-frame object actions ``(B, 6)``, as :class:`~mani_assembly.control.motion_tracking.MotionTracker`
does.
"""

from __future__ import annotations

import torch

from mani_assembly.control.observed import observed


class BlindPush:
    """``push(env) -> action (B, 6)``: ``push_m`` along the insertion axis per step, no rotation (see the module)."""

    def __init__(self, push_m: float = 0.01):
        self.push_m = float(push_m)

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset: the push reads nothing and remembers nothing."""

    def __call__(self, env) -> torch.Tensor:
        view = observed(env)
        translation = view.insertion_axis * (self.push_m / view.action_pos_scale)
        return torch.cat([translation, torch.zeros_like(translation)], dim=1).clamp(-1.0, 1.0)


class RandomActions:
    """``random(env) -> action (B, 6)`` uniform in ``[-1, 1]``; :meth:`reset` seeds the draws with the episode."""

    def __init__(self):
        self.generator = torch.Generator()
        self.generator.manual_seed(0)

    def reset(self, seed: int | None = None) -> None:
        self.generator.manual_seed(0 if seed is None else int(seed))

    def __call__(self, env) -> torch.Tensor:
        view = observed(env)
        action = torch.rand((view.num_envs, 6), generator=self.generator) * 2.0 - 1.0
        return action.to(view.device)
