"""Confidence intervals for success rates: Wilson intervals per task, a paired bootstrap for a suite's mean, and the
spread of a result across training seeds."""

from __future__ import annotations

import math
import numbers

import numpy as np

__all__ = ["paired_bootstrap_mean", "seed_spread", "wilson_interval"]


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


def _outcome_matrix(outcomes) -> np.ndarray:
    """``outcomes`` (tasks x episodes, or one task's episodes) as a float matrix; clear errors on bad shapes."""
    if isinstance(outcomes, np.ndarray):
        matrix = outcomes
    else:
        rows = list(outcomes)
        if not rows:
            raise ValueError("paired_bootstrap_mean: no outcomes (need tasks x episodes)")
        if all(isinstance(r, numbers.Number) for r in rows):  # one task
            rows = [rows]
        lengths = [len(r) for r in rows]
        if len(set(lengths)) != 1:
            raise ValueError(
                "paired_bootstrap_mean: ragged outcomes, episodes per task "
                f"{lengths}: every task needs the same seeds (episodes are paired across tasks)"
            )
        matrix = np.asarray(rows)
    matrix = np.asarray(matrix, dtype=float)
    if matrix.ndim == 1:
        matrix = matrix[None]
    if matrix.ndim != 2 or matrix.size == 0:
        raise ValueError(f"paired_bootstrap_mean: outcomes must be tasks x episodes, got shape {matrix.shape}")
    if not np.all(np.isfinite(matrix)) or matrix.min() < 0.0 or matrix.max() > 1.0:
        raise ValueError("paired_bootstrap_mean: outcomes must be success indicators in [0, 1]")
    return matrix


def paired_bootstrap_mean(
    outcomes, n_boot: int = 10000, seed: int = 0, level: float = 0.95, paired: bool = True
) -> tuple[float, float, float]:
    """The mean success over tasks and a percentile bootstrap interval for it: ``(mean, low, high)``.

    ``outcomes`` is tasks x episodes (0/1 per episode, in seed order). An episode seed gives every task the same
    grasp and the same pose error, so outcomes are paired across tasks: the bootstrap resamples episode indices
    jointly for all tasks (``paired=False`` resamples each task on its own, the interval of independent tasks).
    Deterministic for a ``seed``.
    """
    matrix = _outcome_matrix(outcomes)
    if isinstance(n_boot, bool) or not isinstance(n_boot, numbers.Integral) or n_boot < 1:
        raise ValueError(f"paired_bootstrap_mean: n_boot must be a positive integer, got {n_boot!r}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"paired_bootstrap_mean: level must be in (0, 1), got {level}")
    tasks, episodes = matrix.shape
    rng = np.random.default_rng(seed)
    chunk = max(1, 2_000_000 // max(episodes, 1))  # bound the index arrays to ~16 MB
    boot = np.empty(n_boot)
    per_episode = matrix.mean(axis=0)  # paired: a resample's suite mean is the mean of its per-episode task means
    for start in range(0, n_boot, chunk):
        size = min(chunk, n_boot - start)
        if paired:
            boot[start : start + size] = per_episode[rng.integers(0, episodes, (size, episodes))].mean(axis=1)
        else:
            total = np.zeros(size)
            for row in matrix:
                total += row[rng.integers(0, episodes, (size, episodes))].mean(axis=1)
            boot[start : start + size] = total / tasks
    alpha = (1.0 - level) / 2.0
    low, high = np.quantile(boot, [alpha, 1.0 - alpha])
    return float(matrix.mean()), float(low), float(high)


def seed_spread(values) -> dict:
    """Spread of one number (a mean success) across training seeds: ``mean``, ``std`` (sample, ``ddof=1``; 0 for a
    single seed), ``min``, ``max`` and ``n``."""
    array = np.asarray(list(values), dtype=float)
    if array.ndim != 1 or array.size == 0:
        raise ValueError("seed_spread: need one value per training seed, got none")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"seed_spread: values must be finite, got {array.tolist()}")
    return {
        "mean": float(array.mean()),
        "std": float(array.std(ddof=1)) if array.size > 1 else 0.0,
        "min": float(array.min()),
        "max": float(array.max()),
        "n": int(array.size),
    }
