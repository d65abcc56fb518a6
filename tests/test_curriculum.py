"""The reverse-curriculum schedule."""

from __future__ import annotations

import pytest

from mani_assembly.curriculum import SuccessCurriculum, linear_lower_bound


def test_bound_rises_only_when_the_window_is_full_and_successful():
    c = SuccessCurriculum(step=0.25, threshold=0.8, window=10)
    assert c.update([1] * 9) == 0.0  # window not full yet
    assert c.update([1]) == 0.25
    assert c.update([1] * 5 + [0] * 5) == 0.25  # 50 % is not enough, and the window restarted
    assert c.update([1] * 10) == pytest.approx(0.5)
    for _ in range(5):
        c.update([1] * 10)
    assert c.lower_bound == 1.0


def test_state_round_trip():
    c = SuccessCurriculum(window=4)
    c.update([1, 0, 1])
    d = SuccessCurriculum(window=4)
    d.load_state_dict(c.state_dict())
    assert d.update([1]) == c.update([1])


def test_invalid_settings_and_linear_schedule():
    with pytest.raises(ValueError):
        SuccessCurriculum(step=0.0)
    assert linear_lower_bound(-1) == 0.0 and linear_lower_bound(0.5) == 0.5 and linear_lower_bound(2) == 1.0
