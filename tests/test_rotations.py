"""The fast rotation functions agree with ManiSkill's (pytorch3d's), including near zero and near pi."""

import pytest
import torch
from mani_skill.utils.geometry import rotation_conversions as ms

from mani_assembly import rotations as fast
from mani_assembly.frames import compose_poses, invert_pose


def _quats(n: int, seed: int, dtype=torch.float64) -> torch.Tensor:
    q = torch.randn(n, 4, generator=torch.Generator().manual_seed(seed), dtype=dtype)
    return q / q.norm(dim=-1, keepdim=True)


def _same_rotation(a: torch.Tensor, b: torch.Tensor, tol: float) -> bool:
    return bool(torch.minimum((a - b).abs().amax(-1), (a + b).abs().amax(-1)).max() < tol)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_products_and_rotations_match_maniskill(dtype):
    a, b = _quats(64, 0, dtype), _quats(64, 1, dtype)
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    assert torch.allclose(fast.quaternion_multiply(a, b), ms.quaternion_multiply(a, b), atol=tol)
    assert (fast.quaternion_multiply(a, b)[:, 0] >= 0).all()
    v = torch.randn(64, 3, generator=torch.Generator().manual_seed(2), dtype=dtype)
    assert torch.allclose(fast.quaternion_apply(a, v), ms.quaternion_apply(a, v), atol=10 * tol)
    assert torch.allclose(fast.quaternion_invert(a), ms.quaternion_invert(a))


@pytest.mark.parametrize("scale", [1e-9, 1e-4, 1.0, 3.1])
def test_axis_angle_round_trip_matches_maniskill(scale):
    v = torch.randn(32, 3, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    v = v / v.norm(dim=-1, keepdim=True) * scale
    q = fast.axis_angle_to_quaternion(v)
    assert _same_rotation(q, ms.axis_angle_to_quaternion(v), 1e-12)
    assert torch.allclose(fast.quaternion_to_axis_angle(q), v, atol=1e-9)
    assert torch.allclose(fast.quaternion_to_axis_angle(q), ms.quaternion_to_axis_angle(q), atol=1e-9)
    assert torch.allclose(fast.quaternion_to_axis_angle(-q), v, atol=1e-9)  # either sign of q


def test_pose_compose_and_invert():
    p = torch.randn(16, 3, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    a = torch.cat([p, _quats(16, 5)], dim=1)
    b = torch.cat([p.flip(0), _quats(16, 6)], dim=1)
    ab = compose_poses(a, b)
    ref_p = a[:, :3] + ms.quaternion_apply(a[:, 3:], b[:, :3])
    assert torch.allclose(ab[:, :3], ref_p, atol=1e-12)
    identity = compose_poses(invert_pose(a), a)
    assert torch.allclose(identity[:, :3], torch.zeros(16, 3, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(
        identity[:, 3:].abs(), torch.tensor([1.0, 0, 0, 0], dtype=torch.float64).expand(16, 4), atol=1e-12
    )


def test_euler_xyz_matches_maniskill():
    q = _quats(64, 7)
    ref = ms.matrix_to_euler_angles(ms.quaternion_to_matrix(q), "XYZ")
    assert torch.allclose(fast.quaternion_to_euler_xyz(q), ref, atol=1e-9)
