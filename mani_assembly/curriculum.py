"""The reverse curriculum of path-guided resets (paper, section 3.4).

With ``reset_mode="guided"`` an insertion task starts the part at a random point of its planned path, which runs from
the pre-insertion pose, ``H`` above the hole's opening, on into the hole to ``d`` = half the success depth
(``GUIDED_INSIDE_FRACTION``): the start is at a fraction uniform in ``[lower_bound, 1]`` of that stretch, counted from
its inner end. ``lower_bound = 0`` lets episodes start already in the hole, "close to the goal" (the true part on the
path, whatever the noise), where even a random policy sometimes succeeds (1 of 40,
``python -m mani_assembly.bench.exploration``, against 0 of 40 when the path stopped at the opening); raising it
moves the starts "incrementally higher above the hole" until, at 1, every episode starts at the pre-insertion pose
(``reset_mode="nominal"``).

A training script drives the bound through the reset options of each env:
``env.reset(options={"guided_lower_bound": curriculum.lower_bound})`` (with vectorized envs, pass the same options to
the vector env's ``reset``; auto-resets keep the last value, held by each env). :class:`SuccessCurriculum` is the
default schedule.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field


@dataclass
class SuccessCurriculum:
    """Raise the lower bound by ``step`` whenever the recent success rate reaches ``threshold``.

    ``update(successes)`` takes the episode outcomes (0/1) finished since the last call; the rate is taken over the
    last ``window`` episodes and the window is cleared after each raise, so each level must be earned afresh.
    """

    start: float = 0.0
    step: float = 0.1
    threshold: float = 0.8
    window: int = 100
    lower_bound: float = field(init=False)
    _recent: deque = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not 0.0 <= self.start <= 1.0 or not 0.0 < self.step <= 1.0 or not 0.0 < self.threshold <= 1.0:
            raise ValueError("SuccessCurriculum: start in [0, 1], step in (0, 1], threshold in (0, 1] required")
        self.lower_bound = self.start
        self._recent = deque(maxlen=self.window)

    def update(self, successes) -> float:
        self._recent.extend(float(s) for s in successes)
        full = len(self._recent) == self.window
        if full and sum(self._recent) / self.window >= self.threshold and self.lower_bound < 1.0:
            self.lower_bound = min(1.0, self.lower_bound + self.step)
            self._recent.clear()
        return self.lower_bound

    def state_dict(self) -> dict:
        return {"lower_bound": self.lower_bound, "recent": list(self._recent)}

    def load_state_dict(self, state: dict) -> None:
        self.lower_bound = float(state["lower_bound"])
        self._recent = deque(state["recent"], maxlen=self.window)


def linear_lower_bound(progress: float, start: float = 0.0, end: float = 1.0) -> float:
    """The linear alternative: the bound as a function of training progress in [0, 1]."""
    progress = min(max(progress, 0.0), 1.0)
    return start + (end - start) * progress
