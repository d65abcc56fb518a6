"""The non-guided training start: a pre-insertion distance drawn uniformly or log-uniformly, seeded, refused when a
log-uniform range reaches zero or the sampling has no name we know."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mani_assembly.envs  # noqa: F401
from mani_assembly.envs.insertion.sampling import PATH, draw_pre_insertion, episode_rng


def test_log_uniform_puts_as_many_starts_in_each_factor_of_ten():
    draws = np.array([draw_pre_insertion(episode_rng(s, PATH), (0.001, 0.1), "log_uniform") for s in range(4000)])
    assert draws.min() >= 0.001 and draws.max() <= 0.1
    assert abs(np.mean(draws < 0.01) - 0.5) < 0.03  # 1-10 mm as often as 10-100 mm
    assert abs(np.mean(draws < 0.005) - np.log(5) / np.log(100)) < 0.03  # a third within 5 mm of the mouth
    uniform = np.array([draw_pre_insertion(episode_rng(s, PATH), (0.001, 0.1)) for s in range(4000)])
    assert np.mean(uniform < 0.005) < 0.06  # uniform: 1 start in 25
    # the uniform draw is the stream's first uniform, as before the option existed: the same seed, the same start
    assert draw_pre_insertion(episode_rng(7, PATH), (0.05, 0.1)) == episode_rng(7, PATH).uniform(0.05, 0.1)


def test_bad_starts_are_refused_with_the_reason():
    with pytest.raises(ValueError, match=r"needs 0 < low <= high"):
        gym.make("FMBPegInsert-v1", pre_insertion_range=(0.0, 0.1), pre_insertion_sampling="log_uniform")
    with pytest.raises(ValueError, match=r"pre_insertion_sampling 'normal' is not one of: uniform, log_uniform"):
        gym.make("FMBPegInsert-v1", pre_insertion_sampling="normal")
