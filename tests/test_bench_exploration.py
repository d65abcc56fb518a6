"""mani_assembly.bench.exploration: the policies it measures, and one real episode of each kind of start."""

from __future__ import annotations

import numpy as np
import pytest

from mani_assembly.bench.exploration import PUSH, policy_action, start_successes


def test_the_push_policy_moves_along_the_insertion_direction_only_and_a_wrong_name_is_refused():
    rng = np.random.default_rng(0)
    push = policy_action("push", rng, -1.0)
    assert push.shape == (1, 6) and push[0, 2] == pytest.approx(-PUSH) and np.count_nonzero(push) == 1
    noisy = np.stack([policy_action("random", rng, -1.0)[0] for _ in range(2000)])
    assert abs(noisy.mean()) < 0.02 and noisy.std() == pytest.approx(np.exp(-1.0), rel=0.1)
    with pytest.raises(ValueError, match="policy 'spiral' is not one of: random, push, push\\+random"):
        policy_action("spiral", rng, -1.0)


def test_pushing_from_the_pre_insertion_pose_succeeds_when_the_observation_alone_is_off():
    """At curriculum level 1 every start is the pre-insertion pose, on the axis under observation noise (the
    observation is off, the part is not): a push along the axis is all it takes."""
    wins, n = start_successes("push", 2, "observation", lower_bound=1.0)
    assert (wins, n) == (2, 2)
