"""Wilson score intervals against known values; the paired bootstrap of a suite mean; the spread across seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binomtest, norm

from mani_assembly.evaluation import paired_bootstrap_mean, seed_spread, wilson_interval

# Published / closed-form values for the 95 % Wilson interval with z = 1.96.
KNOWN = [
    (0, 10, 0.0, 0.2775),
    (10, 10, 0.7225, 1.0),
    (5, 10, 0.2366, 0.7634),
    (54, 100, 0.4426, 0.6344),
    (1, 10, 0.0179, 0.4042),
    (72, 100, 0.6251, 0.7986),
]


@pytest.mark.parametrize("successes,n,low,high", KNOWN)
def test_known_values(successes: int, n: int, low: float, high: float) -> None:
    got = wilson_interval(successes, n)
    assert got == pytest.approx((low, high), abs=5e-5)


def test_closed_forms_at_the_edges() -> None:
    z2 = 1.96**2
    for n in (1, 10, 50, 100, 1000):
        assert wilson_interval(0, n) == (0.0, pytest.approx(z2 / (n + z2), rel=1e-12))
        assert wilson_interval(n, n) == (pytest.approx(n / (n + z2), rel=1e-12), 1.0)


def test_agrees_with_scipy_and_is_symmetric() -> None:
    z = float(norm.ppf(0.975))
    rng = np.random.default_rng(0)
    for n in rng.integers(1, 500, size=50):
        k = int(rng.integers(0, n + 1))
        ci = binomtest(k, int(n)).proportion_ci(confidence_level=0.95, method="wilson")
        assert wilson_interval(k, int(n), z=z) == pytest.approx((ci.low, ci.high), abs=1e-12)
        low, high = wilson_interval(k, int(n))
        assert 0.0 <= low <= k / n <= high <= 1.0
        mirrored = wilson_interval(int(n) - k, int(n))
        assert mirrored == pytest.approx((1 - high, 1 - low), abs=1e-12)


def test_width_shrinks_with_n_and_grows_with_z() -> None:
    widths = [math.fsum((-lo, hi)) for lo, hi in (wilson_interval(n // 2, n) for n in (10, 100, 1000))]
    assert widths[0] > widths[1] > widths[2]
    lo99, hi99 = wilson_interval(5, 10, z=2.576)
    lo95, hi95 = wilson_interval(5, 10)
    assert lo99 < lo95 and hi99 > hi95


def test_numpy_integers_are_counts() -> None:
    assert wilson_interval(np.int64(54), np.int32(100)) == wilson_interval(54, 100)


@pytest.mark.parametrize(
    "args,error,match",
    [
        ((0, 0), ValueError, "n must be >= 1"),
        ((11, 10), ValueError, r"successes must be in \[0, n=10\]"),
        ((-1, 10), ValueError, "successes must be in"),
        ((5.0, 10), TypeError, "successes must be an integer count"),
        ((True, 10), TypeError, "successes must be an integer count"),
    ],
)
def test_invalid_arguments(args: tuple, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        wilson_interval(*args)
    with pytest.raises(ValueError, match="z must be > 0"):
        wilson_interval(1, 2, z=0.0)


# --- paired bootstrap of a suite mean, spread across training seeds ---------------------------------------------


def _outcomes(tasks: int, episodes: int, p: float, seed: int) -> np.ndarray:
    return (np.random.default_rng(seed).random((tasks, episodes)) < p).astype(int)


def test_paired_bootstrap_is_deterministic_for_a_seed_and_contains_the_mean() -> None:
    outcomes = _outcomes(8, 50, 0.6, seed=1)
    first = paired_bootstrap_mean(outcomes, n_boot=2000, seed=3)
    assert paired_bootstrap_mean(outcomes.tolist(), n_boot=2000, seed=3) == first  # lists and arrays alike
    assert paired_bootstrap_mean(outcomes, n_boot=2000, seed=4) != first
    mean, low, high = first
    assert mean == pytest.approx(outcomes.mean()) and 0.0 <= low < mean < high <= 1.0


def test_paired_bootstrap_narrows_with_more_episodes_and_widens_with_the_level() -> None:
    widths = []
    for episodes in (20, 80, 320):
        _, low, high = paired_bootstrap_mean(_outcomes(8, episodes, 0.5, seed=episodes), n_boot=4000)
        widths.append(high - low)
    assert widths[0] > widths[1] > widths[2]
    outcomes = _outcomes(8, 50, 0.5, seed=0)
    _, lo90, hi90 = paired_bootstrap_mean(outcomes, level=0.90)
    _, lo99, hi99 = paired_bootstrap_mean(outcomes, level=0.99)
    assert lo99 < lo90 and hi99 > hi90


def test_pairing_matters_on_correlated_tasks() -> None:
    episode = _outcomes(1, 60, 0.5, seed=2)[0]
    # every task succeeds on the same episodes (one hard draw fails every peg): pairing keeps that correlation, so the
    # suite mean is as uncertain as one task's rate; resampling tasks independently would understate it ~sqrt(8)x
    same = np.tile(episode, (8, 1))
    _, p_lo, p_hi = paired_bootstrap_mean(same, n_boot=4000)
    _, u_lo, u_hi = paired_bootstrap_mean(same, n_boot=4000, paired=False)
    assert (p_hi - p_lo) > 2.0 * (u_hi - u_lo)
    _, one_lo, one_hi = paired_bootstrap_mean(episode, n_boot=4000)  # one task, as a flat list
    assert p_hi - p_lo == pytest.approx(one_hi - one_lo, abs=0.02)
    # anti-correlated tasks: every episode's mean is 0.5, so the paired interval collapses onto the mean
    opposite = np.stack([episode, 1 - episode] * 4)
    assert paired_bootstrap_mean(opposite) == (0.5, 0.5, 0.5)
    _, u_lo, u_hi = paired_bootstrap_mean(opposite, paired=False)
    assert u_hi - u_lo > 0.05


@pytest.mark.parametrize(
    "outcomes,kwargs,match",
    [
        ([[1, 0, 1], [1, 0]], {}, r"ragged outcomes, episodes per task \[3, 2\]"),
        ([], {}, "no outcomes"),
        ([[0, 2, 1]], {}, r"success indicators in \[0, 1\]"),
        (np.zeros((2, 0)), {}, "tasks x episodes"),
        ([[1, 0]], {"level": 1.5}, r"level must be in \(0, 1\)"),
        ([[1, 0]], {"n_boot": 0}, "n_boot must be a positive integer"),
    ],
)
def test_paired_bootstrap_rejects_bad_input(outcomes, kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        paired_bootstrap_mean(outcomes, **kwargs)


def test_seed_spread() -> None:
    spread = seed_spread([0.8, 0.9, 0.7])
    assert spread == {"mean": pytest.approx(0.8), "std": pytest.approx(0.1), "min": 0.7, "max": 0.9, "n": 3}
    assert seed_spread([0.5]) == {"mean": 0.5, "std": 0.0, "min": 0.5, "max": 0.5, "n": 1}
    with pytest.raises(ValueError, match="one value per training seed"):
        seed_spread([])
