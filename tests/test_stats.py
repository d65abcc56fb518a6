"""Wilson score intervals against known values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binomtest, norm

from mani_assembly.evaluation import wilson_interval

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
