"""ArmIK: pinocchio damped-least-squares IK used for the arms' joint targets on the CPU."""

from __future__ import annotations

from pathlib import Path

import mani_skill
import numpy as np
import pytest

from mani_assembly.control.ik import ArmIK

ROBOTS = {
    "panda": ("panda/panda_v2.urdf", "panda_hand_tcp", [f"panda_joint{i}" for i in range(1, 8)]),
    "xarm7": ("xarm7/xarm7.urdf", "link_eef", [f"joint{i}" for i in range(1, 8)]),
}


def _arm(name: str) -> ArmIK:
    urdf, link, joints = ROBOTS[name]
    return ArmIK(Path(mani_skill.__file__).parent / "assets" / "robots" / urdf, link, joints)


@pytest.mark.parametrize("robot", list(ROBOTS))
def test_reaches_poses_of_known_configurations_from_nearby_starts(robot):
    ik, rng = _arm(robot), np.random.default_rng(0)
    errors, inside = [], True
    for _ in range(100):
        q = rng.uniform(0.8 * ik.lower, 0.8 * ik.upper)
        result = ik.solve(ik.fk(q), q + rng.normal(0.0, 0.05, q.shape))
        errors.append(max(result.position_error, result.rotation_error))
        inside &= bool(np.all(result.q >= ik.lower) and np.all(result.q <= ik.upper))
        assert np.allclose(ik.fk(result.q)[:3, 3], ik.fk(q)[:3, 3], atol=1e-3)
    assert inside
    assert np.mean(np.array(errors) < 1e-6) >= 0.95 and np.median(errors) < 1e-8


def test_an_unreachable_target_returns_the_best_feasible_configuration():
    ik = _arm("panda")
    target = np.eye(4)
    target[:3, 3] = [2.0, 0.0, 0.5]  # 2 m away: beyond the Panda's reach
    result = ik.solve(target, np.zeros(7))
    assert result.position_error > 0.5 and np.all(result.q >= ik.lower) and np.all(result.q <= ik.upper)


def test_unknown_frame_or_joint_is_a_clear_error():
    urdf, _, joints = ROBOTS["panda"]
    path = Path(mani_skill.__file__).parent / "assets" / "robots" / urdf
    with pytest.raises(ValueError, match="no frame named 'nope'"):
        ArmIK(path, "nope", joints)
    with pytest.raises(ValueError, match="no joints named"):
        ArmIK(path, "panda_hand_tcp", ["panda_joint9"])
