"""The insertion frame: the one place where a straight-line insertion is turned into a top-down one.

Every straight-line insertion, whatever its direction in the world, is expressed in a frame whose origin is the goal
(the pose the held part must reach) and whose z axis points *against* the insertion direction, so that in this frame the
part always moves straight down (-z) onto the origin. The rotation about z is fixed by a deterministic secondary axis,
so that the frame is a function of the task instance alone. Observations, actions, the reset curriculum, the
controllers and evaluation all use this module (``ARCHITECTURE.md``: one insertion-frame implementation).

Conventions: poses are ``(B, 7)`` tensors ``[x, y, z, qw, qx, qy, qz]`` (ManiSkill/SAPIEN, metres, wxyz quaternions);
ManiSkill ``Pose`` objects are accepted wherever a pose is read. Everything is batched over the leading dimension,
keeps the input dtype (float32 or float64) and device. A twist is ``(B, 6)``
``[linear velocity (m/s), angular velocity (rad/s)]``; a delta pose is ``(B, 6)`` ``[translation (m), rotation
vector (rad)]``.
"""

from __future__ import annotations

import numpy as np
import torch
from mani_skill.utils.geometry.rotation_conversions import (
    matrix_to_quaternion,
    matrix_to_rotation_6d,
    quaternion_to_matrix,
    rotation_6d_to_matrix,
)
from mani_skill.utils.structs.pose import Pose

from mani_assembly.rotations import (
    axis_angle_to_quaternion,
    quaternion_apply,
    quaternion_invert,
    quaternion_multiply,
)

__all__ = [
    "DEGENERATE_TOL",
    "apply_delta_pose",
    "compose_poses",
    "frame_delta_to_world_delta",
    "frame_to_world_pose",
    "frame_to_world_twist",
    "insertion_direction_from_path",
    "insertion_frame",
    "invert_pose",
    "matrix_pose",
    "pose_matrices",
    "pose_matrix",
    "rotation_6d",
    "rotation_6d_to_quaternion",
    "world_to_frame_pose",
    "world_to_frame_twist",
]

DEGENERATE_TOL = 1e-3
"""A candidate secondary axis whose component perpendicular to the frame's z axis is shorter than this (relative to
its own length: the sine of its angle to z) is treated as parallel to z and the next candidate is used."""

_DIRECTION_EPS = 1e-9


def pose_matrices(pose: torch.Tensor | Pose) -> torch.Tensor:
    """Homogeneous 4x4 matrices ``(B, 4, 4)`` of poses ``(B, 7)`` (for numpy kinematics and geometry code)."""
    raw = _raw(pose)
    out = torch.zeros(raw.shape[:-1] + (4, 4), dtype=raw.dtype, device=raw.device)
    out[..., :3, :3] = quaternion_to_matrix(raw[..., 3:] / raw[..., 3:].norm(dim=-1, keepdim=True))
    out[..., :3, 3] = raw[..., :3]
    out[..., 3, 3] = 1.0
    return out


def pose_matrix(pose: np.ndarray | torch.Tensor | Pose) -> np.ndarray:
    """One pose as a float64 numpy 4x4 matrix: a ``(7,)`` array or tensor, or the first of a batch or a ``Pose``
    (the numpy side of the sim: fixtures, grasps, part poses read back)."""
    raw = _raw(pose) if isinstance(pose, Pose) else torch.as_tensor(pose)
    return pose_matrices(raw.reshape(-1, 7)[:1].double().cpu())[0].numpy()


def matrix_pose(m: np.ndarray) -> np.ndarray:
    """A 4x4 matrix as a numpy pose ``(7,)`` ``[x, y, z, qw, qx, qy, qz]`` (float64): :func:`pose_matrix` undone."""
    m = np.asarray(m)
    return np.concatenate([m[:3, 3], matrix_to_quaternion(torch.as_tensor(m[:3, :3], dtype=torch.float64)).numpy()])


def mean_pose(matrices: list[np.ndarray]) -> np.ndarray:
    """The mean of rigid 4x4 transforms: the mean translation, and the rotation nearest the mean rotation matrix
    (its chordal L2 mean, through the SVD); one transform comes back as it is."""
    if len(matrices) == 1:
        return np.asarray(matrices[0], dtype=np.float64)
    stack = np.asarray(matrices, dtype=np.float64)
    u, _, vt = np.linalg.svd(stack[:, :3, :3].sum(axis=0))
    out = np.eye(4)
    out[:3, :3] = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    out[:3, 3] = stack[:, :3, 3].mean(axis=0)
    return out


def _raw(pose: torch.Tensor | Pose) -> torch.Tensor:
    """A pose as a ``(B, 7)`` tensor (``Pose.create`` would downcast float64, so it is not used here)."""
    raw = pose.raw_pose if isinstance(pose, Pose) else pose
    if raw.shape[-1] != 7:
        raise ValueError(f"a pose must be (B, 7) [x, y, z, qw, qx, qy, qz], got shape {tuple(raw.shape)}")
    return raw


def _check_vectors(name: str, v: torch.Tensor, width: int) -> None:
    if v.ndim != 2 or v.shape[-1] != width:
        raise ValueError(f"{name} must have shape (B, {width}), got {tuple(v.shape)}")


def compose_poses(a: torch.Tensor | Pose, b: torch.Tensor | Pose) -> torch.Tensor:
    """``a * b``: the pose ``b`` (given in the frame ``a``) expressed in ``a``'s parent frame, ``(B, 7)``."""
    a, b = _raw(a), _raw(b)
    p = a[..., :3] + quaternion_apply(a[..., 3:], b[..., :3])
    q = quaternion_multiply(a[..., 3:], b[..., 3:])
    return torch.cat([p, q], dim=-1)


def invert_pose(a: torch.Tensor | Pose) -> torch.Tensor:
    """The inverse rigid transform, ``(B, 7)``."""
    a = _raw(a)
    q_inv = quaternion_invert(a[..., 3:])
    return torch.cat([-quaternion_apply(q_inv, a[..., :3]), q_inv], dim=-1)


def insertion_direction_from_path(start_position: torch.Tensor, goal_position: torch.Tensor) -> torch.Tensor:
    """Unit direction of a straight-line insertion from ``start_position`` (pre-insertion) to ``goal_position``."""
    d = goal_position - start_position
    norm = torch.linalg.vector_norm(d, dim=-1, keepdim=True)
    if bool((norm < _DIRECTION_EPS).any()):
        bad = torch.nonzero(norm[..., 0] < _DIRECTION_EPS).flatten().tolist()
        raise ValueError(f"insertion path of zero length (start == goal) for batch entries {bad}")
    return d / norm


def insertion_frame(
    insertion_direction: torch.Tensor,
    goal_pose: torch.Tensor | Pose,
    reference_axis: torch.Tensor | None = None,
    degenerate_tol: float = DEGENERATE_TOL,
) -> torch.Tensor:
    """The insertion frame, ``(B, 7)``, as a pose in the world (the frame-to-world transform).

    - origin: the goal position;
    - z axis: ``-insertion_direction`` (normalised), so in this frame the part moves along -z: top-down;
    - x axis: the first candidate secondary axis, projected onto the plane perpendicular to z and normalised, whose
      projection is not degenerate (``|a - (a.z) z| >= degenerate_tol * |a|``). The candidates, in order:

      1. ``reference_axis`` (world frame; for example the hole's or the grasp's x axis), if given;
      2. the goal frame's x axis;
      3. the goal frame's y axis;
      4. world x, then 5. world y.

      The goal's x and y axes cannot both be parallel to z (one is at least 45 deg away from it), so with the default
      tolerance the chain ends at 3. at the latest and only candidates that move with the goal are used: the frame is
      then SE(3)-equivariant (transforming goal, direction and reference moves the frame along). 4. and 5. are only
      reached with ``degenerate_tol`` above ``sin(45 deg)``;
    - y axis: ``z x x`` (right-handed, a proper rotation for every direction, including exactly +-z).

    ``Pose.create(insertion_frame(...))`` gives a ManiSkill ``Pose`` (in float32). The inputs are validated, which
    costs two host-device synchronisations: build the frame at reset, not every step.
    """
    goal, z = _broadcast_goal_and_z(insertion_direction, _raw(goal_pose))
    goal_rot = quaternion_to_matrix(goal[..., 3:])  # columns: the goal's axes in the world
    eye = torch.eye(3, dtype=z.dtype, device=z.device)
    candidates = [goal_rot[..., :, 0], goal_rot[..., :, 1], eye[0].expand_as(z), eye[1].expand_as(z)]
    if reference_axis is not None:
        _check_vectors("reference_axis", reference_axis, 3)
        candidates.insert(0, reference_axis.to(z.dtype).expand_as(z))
    x = _secondary_axis(z, candidates, degenerate_tol)
    y = torch.cross(z, x, dim=-1)
    rot = torch.stack([x, y, z], dim=-1)
    return torch.cat([goal[..., :3], matrix_to_quaternion(rot)], dim=-1)


def _broadcast_goal_and_z(insertion_direction: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`insertion_frame`'s inputs checked and broadcast to one batch: the goal ``(B, 7)`` and the frame's z
    axis, ``-insertion_direction`` normalised ``(B, 3)``."""
    _check_vectors("insertion_direction", insertion_direction, 3)
    _check_vectors("goal_pose", goal, 7)
    (batch,) = torch.broadcast_shapes(insertion_direction.shape[:1], goal.shape[:1])
    goal = goal.expand(batch, 7)
    direction = insertion_direction.to(goal.dtype).expand(batch, 3)
    norm = torch.linalg.vector_norm(direction, dim=-1, keepdim=True)
    bad_direction = ~(norm[..., 0] >= _DIRECTION_EPS)  # also catches NaN
    bad_goal = ~(torch.linalg.vector_norm(goal[..., 3:], dim=-1) >= 0.5)  # a unit quaternion, give or take
    if bool((bad_direction | bad_goal).any()):
        if bool(bad_direction.any()):
            bad = torch.nonzero(bad_direction).flatten().tolist()
            raise ValueError(f"insertion_direction must be a finite non-zero vector; it is not for batch entries {bad}")
        bad = torch.nonzero(bad_goal).flatten().tolist()
        raise ValueError(f"goal_pose quaternion must be a unit quaternion (wxyz); it is not for batch entries {bad}")
    return goal, -direction / norm


def _secondary_axis(z: torch.Tensor, candidates: list[torch.Tensor], degenerate_tol: float) -> torch.Tensor:
    """The x axis of :func:`insertion_frame`: the first of ``candidates`` whose projection off ``z`` is not
    degenerate, made perpendicular to ``z`` and normalised."""
    # Walk the chain from the last candidate to the first, so the first non-degenerate one wins.
    x = torch.zeros_like(z)
    found = torch.zeros_like(z[..., :1], dtype=torch.bool)
    for axis in reversed(candidates):
        perp = axis - (axis * z).sum(-1, keepdim=True) * z
        perp_norm = torch.linalg.vector_norm(perp, dim=-1, keepdim=True)
        ok = perp_norm >= degenerate_tol * torch.linalg.vector_norm(axis, dim=-1, keepdim=True).clamp_min(1e-30)
        ok = ok & (perp_norm > 0)
        x = torch.where(ok, perp / perp_norm.clamp_min(1e-30), x)
        found = found | ok
    # World x and y are at least 45 deg apart from any z, so this only fails for degenerate_tol > sin(45 deg) or NaN.
    if not bool(found.all()):
        bad = torch.nonzero(~found[..., 0]).flatten().tolist()
        raise ValueError(
            f"insertion_frame: no secondary axis found for batch entries {bad} with degenerate_tol={degenerate_tol} "
            "(use a tolerance below 0.7; NaN in the inputs?)"
        )
    # A second Gram-Schmidt pass: with a reference close to z the first projection keeps ~eps/sin(angle) of z.
    x = x - (x * z).sum(-1, keepdim=True) * z
    return x / torch.linalg.vector_norm(x, dim=-1, keepdim=True)


def world_to_frame_pose(frame: torch.Tensor | Pose, pose_world: torch.Tensor | Pose) -> torch.Tensor:
    """A world pose expressed in ``frame`` (``frame^-1 * pose``), ``(B, 7)``."""
    return compose_poses(invert_pose(frame), pose_world)


def frame_to_world_pose(frame: torch.Tensor | Pose, pose_frame: torch.Tensor | Pose) -> torch.Tensor:
    """A pose given in ``frame`` expressed in the world (``frame * pose``), ``(B, 7)``."""
    return compose_poses(frame, pose_frame)


def world_to_frame_twist(frame: torch.Tensor | Pose, twist_world: torch.Tensor) -> torch.Tensor:
    """A body's world-frame twist ``[v, w]`` with its axes rotated into ``frame``, ``(B, 6)``.

    The frame is fixed in the world, so only the coordinates change: ``v`` stays the velocity of the same material
    point (for ManiSkill actors, the centre of mass) and no ``p x w`` term appears.
    """
    _check_vectors("twist_world", twist_world, 6)
    q_inv = quaternion_invert(_raw(frame)[..., 3:])
    return torch.cat([quaternion_apply(q_inv, twist_world[..., :3]), quaternion_apply(q_inv, twist_world[..., 3:])], -1)


def frame_to_world_twist(frame: torch.Tensor | Pose, twist_frame: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`world_to_frame_twist`, ``(B, 6)``."""
    _check_vectors("twist_frame", twist_frame, 6)
    q = _raw(frame)[..., 3:]
    return torch.cat([quaternion_apply(q, twist_frame[..., :3]), quaternion_apply(q, twist_frame[..., 3:])], -1)


def frame_delta_to_world_delta(frame: torch.Tensor | Pose, delta_frame: torch.Tensor) -> torch.Tensor:
    """A delta pose ``[dp, dr]`` whose axes are the frame's, with its axes rotated into the world, ``(B, 6)``.

    With :func:`apply_delta_pose` this is consistent with acting in the frame:
    ``apply_delta_pose(P, frame_delta_to_world_delta(F, d)) == F * apply_delta_pose(F^-1 * P, d)``.
    """
    return frame_to_world_twist(frame, delta_frame)


def apply_delta_pose(pose: torch.Tensor | Pose, delta: torch.Tensor) -> torch.Tensor:
    """``pose`` moved by ``delta = [dp, dr]`` (same axes as the pose's parent frame), ``(B, 7)``.

    The translation is added to the position; the rotation vector rotates the orientation about the pose's own origin
    with the axis given in the parent frame: ``q' = exp(dr) * q``. This is the action semantics of the equivariant
    wrapper and the way admittance offsets move the end-effector target.
    """
    pose = _raw(pose)
    _check_vectors("delta", delta, 6)
    q = quaternion_multiply(axis_angle_to_quaternion(delta[..., 3:]), pose[..., 3:])
    return torch.cat([pose[..., :3] + delta[..., :3], q], dim=-1)


def rotation_6d(quat: torch.Tensor) -> torch.Tensor:
    """Continuous 6D rotation representation (Zhou et al. 2019): the first two *columns* of the rotation matrix.

    ``[R[:, 0], R[:, 1]]`` are the body's x and y axes in the parent frame. ManiSkill's
    ``matrix_to_rotation_6d`` (from pytorch3d) takes the first two *rows* instead; it is applied to ``R^T`` here.
    Unlike a quaternion it has no sign ambiguity, so it is a continuous function of the orientation.
    """
    return matrix_to_rotation_6d(quaternion_to_matrix(quat).transpose(-1, -2))


def rotation_6d_to_quaternion(d6: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`rotation_6d` (Gram-Schmidt, so any non-degenerate 6-vector maps to a rotation); ``w >= 0``."""
    return matrix_to_quaternion(rotation_6d_to_matrix(d6).transpose(-1, -2))
