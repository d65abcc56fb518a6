"""Stuck detection: too little progress along the path over N control steps, short of the goal."""

from __future__ import annotations

import pytest
import torch

from mani_assembly.control import StuckConfig, StuckDetector


def _feed(detector: StuckDetector, progress: torch.Tensor, at_goal: torch.Tensor | None = None) -> torch.Tensor:
    """Feed a (T, B) progress sequence; return the (T, B) stuck flags."""
    at_goal = torch.zeros(progress.shape, dtype=torch.bool) if at_goal is None else at_goal
    return torch.stack([detector.update(p, a) for p, a in zip(progress, at_goal, strict=True)])


def test_moving_env_is_never_stuck_and_stalled_env_is_stuck_after_the_window() -> None:
    cfg = StuckConfig(window_steps=5, min_progress=0.002)
    det = StuckDetector(2, cfg)
    t = torch.arange(20, dtype=torch.float32)
    moving = 0.001 * t  # 1 mm per step: 5 mm per window
    stalled = torch.where(t < 8, 0.001 * t, torch.full_like(t, 0.0075))  # stalls from step 8
    stuck = _feed(det, torch.stack([moving, stalled], -1))
    assert not stuck[:, 0].any()
    # Step k compares with step k - 5: 0.0075 - 0.001 * (k - 5) < 0.002 from k = 11 on
    assert stuck[:, 1].tolist() == [False] * 11 + [True] * 9


def test_not_stuck_before_a_full_window_nor_at_the_goal() -> None:
    det = StuckDetector(3, StuckConfig(window_steps=4, min_progress=0.01))
    still = torch.zeros(10, 3)
    at_goal = torch.zeros(10, 3, dtype=torch.bool)
    at_goal[:, 1] = True  # env 1 sits at the goal
    at_goal[6:, 2] = True  # env 2 reaches it at step 6
    stuck = _feed(det, still, at_goal)
    assert stuck[:, 0].tolist() == [False] * 4 + [True] * 6  # needs 4 earlier values first
    assert not stuck[:, 1].any()
    assert stuck[:, 2].tolist() == [False] * 4 + [True] * 2 + [False] * 4


def test_threshold_is_strict_and_going_backwards_counts_as_no_progress() -> None:
    det = StuckDetector(3, StuckConfig(window_steps=2, min_progress=0.25))
    t = torch.arange(8, dtype=torch.float64)
    # per step: exactly the threshold over the window; just below it; backwards
    progress = torch.stack([0.125 * t, 0.12 * t, -0.5 * t], -1)
    stuck = _feed(det, progress)
    assert not stuck[:, 0].any()
    assert stuck[2:, 1].all() and stuck[2:, 2].all()
    assert not stuck[:2].any()


def test_oscillating_without_net_progress_is_stuck() -> None:
    det = StuckDetector(1, StuckConfig(window_steps=4, min_progress=0.002))
    wiggle = 0.01 * torch.tensor([0.0, 1, 0, 1, 0, 1, 0, 1, 0, 1])[:, None]  # +-1 cm, no net progress
    stuck = _feed(det, wiggle)
    assert stuck[4:, 0].all()


def test_reset_starts_a_new_window_per_env() -> None:
    det = StuckDetector(2, StuckConfig(window_steps=3, min_progress=0.01))
    _feed(det, torch.zeros(5, 2))
    assert det.update(torch.zeros(2), torch.zeros(2, dtype=torch.bool)).tolist() == [True, True]
    det.reset(torch.tensor([1]))
    stuck = _feed(det, torch.zeros(4, 2))
    assert stuck[:, 0].all()
    assert stuck[:, 1].tolist() == [False, False, False, True]
    det.reset(torch.tensor([True, False]))
    assert det.update(torch.zeros(2), torch.zeros(2, dtype=torch.bool)).tolist() == [False, True]
    det.reset()
    assert torch.equal(det.steps, torch.zeros(2, dtype=torch.long))


def test_matches_a_reference_implementation_on_random_signals() -> None:
    g = torch.Generator().manual_seed(0)
    n_steps, n_envs, window, threshold = 60, 16, 7, 0.003
    increments = torch.rand(n_steps, n_envs, generator=g) * 0.002 - 0.0003
    increments[20:35, :8] = 0.0  # a stall
    progress = increments.cumsum(0)
    at_goal = progress > 0.05
    stuck = _feed(StuckDetector(n_envs, StuckConfig(window, threshold)), progress, at_goal)
    expected = torch.zeros_like(stuck)
    expected[window:] = (progress[window:] - progress[:-window] < threshold) & ~at_goal[window:]
    assert torch.equal(stuck, expected)
    assert expected.any() and not expected.all()


def test_validation() -> None:
    with pytest.raises(ValueError, match="window_steps must be an int >= 1"):
        StuckConfig(window_steps=0)
    with pytest.raises(ValueError, match="min_progress must be > 0"):
        StuckConfig(min_progress=0.0)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        StuckDetector(2).update(torch.zeros(3), torch.zeros(3, dtype=torch.bool))
