"""Confidence intervals for success rates."""

from __future__ import annotations

import math
import numbers

__all__ = ["wilson_interval"]


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion ``successes / n`` (95 % for the default ``z = 1.96``).

    Unlike the normal (Wald) interval it stays inside [0, 1] and does not collapse to a point at 0 or n successes,
    which matters for the 50-100 episode evaluations of a success rate. Returns ``(low, high)``.
    """
    for name, value in (("successes", successes), ("n", n)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise TypeError(f"wilson_interval: {name} must be an integer count, got {value!r}")
    if n <= 0:
        raise ValueError(f"wilson_interval: n must be >= 1 episode, got {n}")
    if not 0 <= successes <= n:
        raise ValueError(f"wilson_interval: successes must be in [0, n={n}], got {successes}")
    if not z > 0:
        raise ValueError(f"wilson_interval: z must be > 0, got {z}")
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    center = (p + z2 / (2.0 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n)) / denom
    low = 0.0 if successes == 0 else max(0.0, center - half)
    high = 1.0 if successes == n else min(1.0, center + half)
    return low, high
