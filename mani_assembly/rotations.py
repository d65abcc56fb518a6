"""Quaternion arithmetic on batched tensors, in as few torch operations as possible.

One CPU control step of an insertion task composes poses and converts rotations a few dozen times on one-row
tensors, where every torch operation costs microseconds whatever its size. ManiSkill's (pytorch3d's) functions take
20-40 operations each (unbind, stack, standardize), which made them most of a step's cost (docs/physics.md, "Step
cost"). These are drop-in replacements with the same conventions: wxyz quaternions ``(..., 4)``, rotation vectors
``(..., 3)`` (axis times angle, rad); products standardized to
``w >= 0`` as ManiSkill's are. Poses are composed by ``frames.compose_poses`` and ``frames.invert_pose``, which use
these. ``tests/test_rotations.py`` checks them against ManiSkill's.
"""

from __future__ import annotations

import functools

import torch

__all__ = [
    "axis_angle_to_quaternion",
    "quaternion_apply",
    "quaternion_invert",
    "quaternion_multiply",
    "quaternion_to_axis_angle",
    "quaternion_to_euler_xyz",
]

_SMALL_ANGLE = 1e-6


@functools.lru_cache(maxsize=8)
def _hamilton_table(dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """``(16, 4)``: the Hamilton product as a linear map of the outer product ``a_i b_j`` (flattened)."""
    table = torch.zeros(4, 4, 4, dtype=dtype)
    # (i, j, k, sign): a_i b_j contributes sign to component k
    terms = [
        (0, 0, 0, 1), (1, 1, 0, -1), (2, 2, 0, -1), (3, 3, 0, -1),
        (0, 1, 1, 1), (1, 0, 1, 1), (2, 3, 1, 1), (3, 2, 1, -1),
        (0, 2, 2, 1), (2, 0, 2, 1), (3, 1, 2, 1), (1, 3, 2, -1),
        (0, 3, 3, 1), (3, 0, 3, 1), (1, 2, 3, 1), (2, 1, 3, -1),
    ]  # fmt: skip
    for i, j, k, sign in terms:
        table[i, j, k] = sign
    return table.reshape(16, 4).to(device)


def quaternion_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """The Hamilton product ``a * b`` (broadcast over leading dimensions), standardized to ``w >= 0``."""
    if a.shape != b.shape:  # torch.broadcast_tensors costs as much as the product itself on one row
        a, b = torch.broadcast_tensors(a, b)
    outer = (a.unsqueeze(-1) * b.unsqueeze(-2)).flatten(-2)
    out = outer @ _hamilton_table(a.dtype, a.device)
    return torch.where(out[..., :1] < 0, -out, out)  # a tensor select: half the cost of a scalar one times out


def quaternion_invert(q: torch.Tensor) -> torch.Tensor:
    """The conjugate (the inverse of a unit quaternion)."""
    return q * _conjugation(q.dtype, q.device)


@functools.lru_cache(maxsize=8)
def _conjugation(dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    return torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=dtype, device=device)


def quaternion_apply(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate the vectors ``v (..., 3)`` by the unit quaternions ``q (..., 4)``."""
    if q.shape[:-1] != v.shape[:-1]:
        q, v = torch.broadcast_tensors(q, torch.cat([torch.zeros_like(v[..., :1]), v], dim=-1))
        v = v[..., 1:]
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * torch.linalg.cross(u, v, dim=-1)
    return v + w * t + torch.linalg.cross(u, t, dim=-1)


def axis_angle_to_quaternion(rotvec: torch.Tensor) -> torch.Tensor:
    """Unit quaternions of rotation vectors ``(..., 3)`` (exact, with a Taylor expansion near zero)."""
    angle = torch.linalg.vector_norm(rotvec, dim=-1, keepdim=True)
    half = 0.5 * angle
    small = angle < _SMALL_ANGLE
    scale = torch.where(small, 0.5 - angle * angle / 48.0, torch.sin(half) / angle.masked_fill(small, 1.0))
    return torch.cat([torch.cos(half), rotvec * scale], dim=-1)


def quaternion_to_axis_angle(q: torch.Tensor) -> torch.Tensor:
    """Rotation vectors ``(..., 3)`` of unit quaternions (the rotation of angle <= pi)."""
    q = torch.where(q[..., :1] < 0, -q, q)
    norm = torch.linalg.vector_norm(q[..., 1:], dim=-1, keepdim=True)
    angle = 2.0 * torch.atan2(norm, q[..., :1])
    small = norm < _SMALL_ANGLE
    scale = torch.where(small, 2.0 / q[..., :1].clamp(min=_SMALL_ANGLE), angle / norm.masked_fill(small, 1.0))
    return q[..., 1:] * scale


def quaternion_to_euler_xyz(q: torch.Tensor) -> torch.Tensor:
    """Angles ``(a, b, c)`` with ``R = Rx(a) Ry(b) Rz(c)`` (ManiSkill's ``matrix_to_euler_angles(R, "XYZ")``)."""
    w, x, y, z = q.unbind(-1)
    r02, r12, r22 = 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)
    r01, r00 = 2.0 * (x * y - w * z), 1.0 - 2.0 * (y * y + z * z)
    return torch.stack([torch.atan2(-r12, r22), torch.asin(r02.clamp(-1.0, 1.0)), torch.atan2(-r01, r00)], dim=-1)
