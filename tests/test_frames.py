"""Properties of the insertion frame (they are its specification) and of the world <-> frame helpers."""

from __future__ import annotations

import pytest
import torch
from mani_skill.utils.geometry.rotation_conversions import (
    matrix_to_quaternion,
    quaternion_apply,
    quaternion_to_matrix,
)
from mani_skill.utils.structs.pose import Pose

from mani_assembly.frames import (
    apply_delta_pose,
    compose_poses,
    frame_delta_to_world_delta,
    frame_to_world_pose,
    frame_to_world_twist,
    insertion_direction_from_path,
    insertion_frame,
    invert_pose,
    rotation_6d,
    rotation_6d_to_quaternion,
    world_to_frame_pose,
    world_to_frame_twist,
)

AXES = torch.tensor([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=torch.float64)
IDENTITY_Q = torch.tensor([1.0, 0, 0, 0], dtype=torch.float64)


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _unit(n: int, g: torch.Generator, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    v = torch.randn(n, 3, generator=g, dtype=dtype)
    return v / v.norm(dim=-1, keepdim=True)


def _random_quat(n: int, g: torch.Generator, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """Uniform random unit quaternions (normalised Gaussians), seeded."""
    q = torch.randn(n, 4, generator=g, dtype=dtype)
    return q / q.norm(dim=-1, keepdim=True)


def _random_pose(n: int, g: torch.Generator, dtype: torch.dtype = torch.float64, scale: float = 1.0) -> torch.Tensor:
    p = scale * torch.randn(n, 3, generator=g, dtype=dtype)
    q = _random_quat(n, g, dtype)
    return torch.cat([p, q], dim=-1)


def _rot(frame: torch.Tensor) -> torch.Tensor:
    return quaternion_to_matrix(frame[..., 3:])


def _assert_same_pose(a: torch.Tensor, b: torch.Tensor, atol: float) -> None:
    """Same position and same rotation (q and -q are the same rotation, so compare matrices)."""
    torch.testing.assert_close(a[..., :3], b[..., :3], atol=atol, rtol=0)
    torch.testing.assert_close(_rot(a), _rot(b), atol=atol, rtol=0)


def _assert_proper_rotation(rot: torch.Tensor, atol: float = 1e-6) -> None:
    eye = torch.eye(3, dtype=rot.dtype).expand_as(rot)
    torch.testing.assert_close(rot.transpose(-1, -2) @ rot, eye, atol=atol, rtol=0)
    torch.testing.assert_close(torch.linalg.det(rot), torch.ones(rot.shape[0], dtype=rot.dtype), atol=atol, rtol=0)


# ---------------------------------------------------------------------------------------------------------------
# The frame itself
# ---------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_axis_directions_give_proper_rotations_with_z_against_insertion(dtype: torch.dtype) -> None:
    g = _gen(0)
    directions = AXES.to(dtype)
    for goal_q in (IDENTITY_Q.to(dtype).expand(6, 4), _random_quat(6, g, dtype)):
        goal = torch.cat([torch.randn(6, 3, generator=g, dtype=dtype), goal_q], dim=-1)
        for reference in (None, AXES.to(dtype), _unit(6, g, dtype)):
            frame = insertion_frame(directions, goal, reference)
            assert frame.dtype == dtype and frame.shape == (6, 7)
            rot = _rot(frame)
            assert torch.isfinite(frame).all()
            _assert_proper_rotation(rot)
            torch.testing.assert_close(rot[..., :, 2], -directions, atol=1e-6, rtol=0)
            torch.testing.assert_close(frame[:, :3], goal[:, :3], atol=0, rtol=0)


def test_plus_and_minus_z_are_not_identity_for_both() -> None:
    """Top-down insertion into an aligned goal is the identity frame; bottom-up is a half turn about x, not identity."""
    goal = torch.cat([torch.zeros(2, 3, dtype=torch.float64), IDENTITY_Q.expand(2, 4)], dim=-1)
    frame = insertion_frame(torch.tensor([[0, 0, -1.0], [0, 0, 1.0]], dtype=torch.float64), goal)
    rot = _rot(frame)
    torch.testing.assert_close(rot[0], torch.eye(3, dtype=torch.float64))
    torch.testing.assert_close(rot[1], torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64)))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_random_directions_give_proper_rotations(dtype: torch.dtype) -> None:
    g = _gen(1)
    n = 1000
    directions = _unit(n, g, dtype) * (0.01 + 10 * torch.rand(n, 1, generator=g, dtype=dtype))  # any length
    goal = _random_pose(n, g, dtype)
    for reference in (None, _unit(n, g, dtype)):
        frame = insertion_frame(directions, goal, reference)
        rot = _rot(frame)
        _assert_proper_rotation(rot)
        torch.testing.assert_close(
            rot[..., :, 2], -directions / directions.norm(dim=-1, keepdim=True), atol=1e-6, rtol=0
        )


def test_x_axis_is_the_projected_reference_axis() -> None:
    g = _gen(2)
    n = 200
    d, goal, ref = _unit(n, g), _random_pose(n, g), _unit(n, g)
    rot = _rot(insertion_frame(d, goal, ref))
    z = -d
    perp = ref - (ref * z).sum(-1, keepdim=True) * z
    torch.testing.assert_close(rot[..., :, 0], perp / perp.norm(dim=-1, keepdim=True), atol=1e-9, rtol=0)
    # Without a reference, the goal's x axis is the reference.
    goal_x = _rot(goal)[..., :, 0]
    torch.testing.assert_close(insertion_frame(d, goal), insertion_frame(d, goal, goal_x), atol=1e-12, rtol=0)


def test_fallback_chain() -> None:
    """reference -> goal x -> goal y -> world x -> world y, each taken when the previous one is parallel to z."""
    g = _gen(3)
    n = 64
    d, goal = _unit(n, g), _random_pose(n, g)
    goal_rot = _rot(goal)
    gx, gy = goal_rot[..., :, 0], goal_rot[..., :, 1]
    # 1. reference parallel (or anti-parallel, any length) to the insertion direction -> goal x
    for ref in (d, -3.0 * d, d + 1e-5 * _unit(n, g)):
        torch.testing.assert_close(insertion_frame(d, goal, ref), insertion_frame(d, goal, gx), atol=1e-12, rtol=0)
    # 2. insertion along the goal's x axis (reference None or also parallel) -> goal y
    frame = insertion_frame(gx, goal)
    torch.testing.assert_close(_rot(frame)[..., :, 0], gy, atol=1e-9, rtol=0)
    frame = insertion_frame(-gx, goal, -gx)
    torch.testing.assert_close(_rot(frame)[..., :, 0], gy, atol=1e-9, rtol=0)


def _goal_from_axes(gx: torch.Tensor, gy: torch.Tensor) -> torch.Tensor:
    q = matrix_to_quaternion(torch.stack([gx, gy, torch.linalg.cross(gx, gy)], dim=-1))
    return torch.cat([torch.zeros(3, dtype=gx.dtype), q])[None]


def test_world_axes_end_the_chain() -> None:
    """For a valid goal, goal x or goal y is always usable (one is >= 45 deg from z); the world axes are only reached
    with a tolerance above sin(45 deg). Goal x and goal y are 45 and 60 deg from z here."""
    s = 0.5**0.5
    world = torch.eye(3, dtype=torch.float64)
    # Inserting down (z = world z): goal x projects onto world y; with tol 0.9 goal x, y are "degenerate" -> world x.
    goal = _goal_from_axes(torch.tensor([0.0, s, s], dtype=torch.float64), torch.tensor([s, -0.5, 0.5]).double())
    down = -world[2:3]
    torch.testing.assert_close(_rot(insertion_frame(down, goal))[0, :, 0], world[1], atol=1e-12, rtol=0)
    torch.testing.assert_close(_rot(insertion_frame(down, goal, degenerate_tol=0.9))[0], world, atol=1e-12, rtol=0)
    # z = world x: goal x, goal y and world x degenerate at tol 0.9 -> world y.
    goal = _goal_from_axes(torch.tensor([s, s, 0.0], dtype=torch.float64), torch.tensor([-0.5, 0.5, s]).double())
    along_x = -world[0:1]
    x_axis = _rot(insertion_frame(along_x, goal, degenerate_tol=0.9))[0, :, 0]
    torch.testing.assert_close(x_axis, world[1], atol=1e-12, rtol=0)
    with pytest.raises(ValueError, match="no secondary axis"):
        insertion_frame(down, goal, degenerate_tol=1.5)


def test_invalid_goal_quaternion_is_refused() -> None:
    goal = torch.zeros(2, 7)
    goal[0, 3] = 1
    with pytest.raises(ValueError, match=r"quaternion.*\[1\]"):
        insertion_frame(torch.tensor([[0, 0, -1.0]]).expand(2, 3), goal)


def test_frame_is_fully_determined_and_ignores_reference_length_and_z_component() -> None:
    g = _gen(4)
    n = 300
    d, goal, ref = _unit(n, g), _random_pose(n, g), _unit(n, g)
    a = insertion_frame(d, goal, ref)
    b = insertion_frame(d.clone(), goal.clone(), ref.clone())
    assert torch.equal(a, b)
    alpha = torch.randn(n, 1, generator=g, dtype=torch.float64)
    scale = 0.1 + 5 * torch.rand(n, 1, generator=g, dtype=torch.float64)
    c = insertion_frame(7.0 * d, goal, scale * ref + alpha * d)  # the "up" ambiguity: only ref's projection matters
    _assert_same_pose(a, c, atol=1e-9)
    # The frame depends on the goal only through its position and (as fallback/default reference) its axes.
    moved_goal = goal.clone()
    moved_goal[:, :3] += 1.0
    torch.testing.assert_close(insertion_frame(d, moved_goal, ref)[:, 3:], a[:, 3:])


def test_frame_is_continuous_in_the_reference_axis() -> None:
    g = _gen(5)
    n = 300
    d, goal, ref = _unit(n, g), _random_pose(n, g), _unit(n, g)
    z = -d
    sin_angle = (ref - (ref * z).sum(-1, keepdim=True) * z).norm(dim=-1)
    keep = sin_angle > 0.1  # away from the degeneracy
    d, goal, ref, sin_angle = d[keep], goal[keep], ref[keep], sin_angle[keep]
    eps = 1e-6
    r0 = _rot(insertion_frame(d, goal, ref))
    r1 = _rot(insertion_frame(d, goal, ref + eps * _unit(len(d), g)))
    change = (r1 - r0).flatten(1).norm(dim=-1)
    assert (change <= 4 * eps / sin_angle).all()  # Lipschitz with constant ~ sqrt(2) / sin(angle to z)


def test_frame_and_direction_from_path() -> None:
    start = torch.tensor([[0.1, 0.2, 0.5], [0.0, 0.3, 0.1]], dtype=torch.float64)
    goal_p = torch.tensor([[0.1, 0.2, 0.4], [0.0, 0.2, 0.1]], dtype=torch.float64)
    d = insertion_direction_from_path(start, goal_p)
    torch.testing.assert_close(d, torch.tensor([[0, 0, -1.0], [0, -1.0, 0]], dtype=torch.float64))
    with pytest.raises(ValueError, match="zero length"):
        insertion_direction_from_path(start, start)


def test_invalid_inputs_name_the_problem() -> None:
    goal = torch.tensor([[0, 0, 0, 1.0, 0, 0, 0]])
    with pytest.raises(ValueError, match="non-zero"):
        insertion_frame(torch.zeros(1, 3), goal)
    with pytest.raises(ValueError, match=r"\(B, 3\)"):
        insertion_frame(torch.zeros(3), goal)
    with pytest.raises(ValueError, match=r"\(B, 7\)"):
        insertion_frame(torch.ones(1, 3), goal[:, :6])


def test_accepts_maniskill_pose_and_broadcasts_a_single_goal() -> None:
    g = _gen(6)
    d = _unit(5, g, torch.float32)
    goal = _random_pose(1, g, torch.float32)
    a = insertion_frame(d, Pose.create(goal))
    b = insertion_frame(d, goal.expand(5, 7))
    torch.testing.assert_close(a, b)
    obj = _random_pose(5, g, torch.float32)
    torch.testing.assert_close(world_to_frame_pose(Pose.create(a), Pose.create(obj)), world_to_frame_pose(a, obj))


# ---------------------------------------------------------------------------------------------------------------
# SE(3) equivariance: the central property
# ---------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("with_reference", [False, True])
def test_object_pose_and_twist_in_frame_are_invariant_under_se3(dtype: torch.dtype, with_reference: bool) -> None:
    g = _gen(7 + with_reference)
    n = 256
    goal = _random_pose(n, g, dtype, scale=0.5)
    d = _unit(n, g, dtype)
    d[:6] = AXES.to(dtype)  # include the axis directions
    ref = _unit(n, g, dtype) if with_reference else None
    if ref is not None:
        ref[6:12] = d[6:12]  # include degenerate references (goal-x fallback is equivariant too)
    obj = compose_poses(goal, _random_pose(n, g, dtype, scale=0.05))  # an object near the goal
    twist = torch.randn(n, 6, generator=g, dtype=dtype)

    frame = insertion_frame(d, goal, ref)
    obj_f = world_to_frame_pose(frame, obj)
    twist_f = world_to_frame_twist(frame, twist)

    for trial in range(3):
        t = _random_pose(n, _gen(100 + trial), dtype, scale=1.0)  # a random rigid transform per env
        tq = t[:, 3:]
        frame_t = insertion_frame(
            quaternion_apply(tq, d), compose_poses(t, goal), None if ref is None else quaternion_apply(tq, ref)
        )
        # The frame moves with the task...
        _assert_same_pose(frame_t, compose_poses(t, frame), atol=1e-5)
        # ...so what the policy sees does not change.
        obj_t = compose_poses(t, obj)
        twist_t = torch.cat([quaternion_apply(tq, twist[:, :3]), quaternion_apply(tq, twist[:, 3:])], -1)
        _assert_same_pose(world_to_frame_pose(frame_t, obj_t), obj_f, atol=1e-5)
        torch.testing.assert_close(world_to_frame_twist(frame_t, twist_t), twist_f, atol=1e-5, rtol=0)
        obj_t_f = world_to_frame_pose(frame_t, obj_t)
        torch.testing.assert_close(rotation_6d(obj_t_f[:, 3:]), rotation_6d(obj_f[:, 3:]), atol=1e-5, rtol=0)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_equivariant_delta_action_moves_object_the_same_relative_to_goal(dtype: torch.dtype) -> None:
    g = _gen(9)
    n = 128
    goal, d, obj = _random_pose(n, g, dtype), _unit(n, g, dtype), _random_pose(n, g, dtype)
    delta_f = 0.01 * torch.randn(n, 6, generator=g, dtype=dtype)
    t = _random_pose(n, g, dtype)
    frame = insertion_frame(d, goal)
    frame_t = insertion_frame(quaternion_apply(t[:, 3:], d), compose_poses(t, goal))
    new = apply_delta_pose(obj, frame_delta_to_world_delta(frame, delta_f))
    new_t = apply_delta_pose(compose_poses(t, obj), frame_delta_to_world_delta(frame_t, delta_f))
    _assert_same_pose(world_to_frame_pose(frame_t, new_t), world_to_frame_pose(frame, new), atol=1e-5)
    # Acting in the world with the mapped delta == acting in the frame with the frame delta.
    in_frame = frame_to_world_pose(frame, apply_delta_pose(world_to_frame_pose(frame, obj), delta_f))
    _assert_same_pose(new, in_frame, atol=1e-5)
    # A pure -z frame delta moves the object along the insertion direction.
    down = torch.zeros(n, 6, dtype=dtype)
    down[:, 2] = -0.01
    moved = apply_delta_pose(obj, frame_delta_to_world_delta(frame, down))
    torch.testing.assert_close(moved[:, :3] - obj[:, :3], 0.01 * d, atol=1e-6, rtol=0)


# ---------------------------------------------------------------------------------------------------------------
# Round trips and helpers
# ---------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_world_frame_world_round_trips_are_identity(dtype: torch.dtype) -> None:
    g = _gen(10)
    n = 500
    frame = insertion_frame(_unit(n, g, dtype), _random_pose(n, g, dtype))
    obj = _random_pose(n, g, dtype)
    twist = torch.randn(n, 6, generator=g, dtype=dtype)
    _assert_same_pose(frame_to_world_pose(frame, world_to_frame_pose(frame, obj)), obj, atol=1e-5)
    _assert_same_pose(world_to_frame_pose(frame, frame_to_world_pose(frame, obj)), obj, atol=1e-5)
    torch.testing.assert_close(
        frame_to_world_twist(frame, world_to_frame_twist(frame, twist)), twist, atol=1e-5, rtol=0
    )
    # The goal sits at the frame origin; the inverse of a pose composes to identity.
    goal = _random_pose(n, g, dtype)
    goal_f = world_to_frame_pose(insertion_frame(_unit(n, g, dtype), goal), goal)
    torch.testing.assert_close(goal_f[:, :3], torch.zeros(n, 3, dtype=dtype), atol=1e-5, rtol=0)
    ident = compose_poses(invert_pose(obj), obj)
    _assert_same_pose(ident, torch.cat([torch.zeros(n, 3, dtype=dtype), IDENTITY_Q.to(dtype).expand(n, 4)], -1), 1e-5)


def test_top_down_frame_is_translation_only() -> None:
    """A top-down insertion into an axis-aligned hole: frame coordinates are world coordinates minus the goal."""
    goal = torch.tensor([[0.3, -0.1, 0.05, 1.0, 0, 0, 0]], dtype=torch.float64)
    frame = insertion_frame(torch.tensor([[0, 0, -1.0]], dtype=torch.float64), goal)
    obj = torch.tensor([[0.31, -0.1, 0.15, 1.0, 0, 0, 0]], dtype=torch.float64)
    torch.testing.assert_close(world_to_frame_pose(frame, obj)[:, :3], torch.tensor([[0.01, 0.0, 0.1]]).double())


def test_rotation_6d_is_first_two_columns_and_round_trips() -> None:
    g = _gen(11)
    q = _random_quat(200, g, torch.float64)
    rot = quaternion_to_matrix(q)
    d6 = rotation_6d(q)
    assert d6.shape == (200, 6)
    torch.testing.assert_close(d6, torch.cat([rot[..., :, 0], rot[..., :, 1]], -1))
    torch.testing.assert_close(rotation_6d(-q), d6)  # no double cover: continuous
    torch.testing.assert_close(quaternion_to_matrix(rotation_6d_to_quaternion(d6)), rot, atol=1e-9, rtol=0)


def test_runs_on_other_devices_when_available() -> None:
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    g = _gen(12)
    d, goal, obj = _unit(8, g), _random_pose(8, g), _random_pose(8, g)
    cpu = world_to_frame_pose(insertion_frame(d, goal), obj)
    gpu = world_to_frame_pose(insertion_frame(d.cuda(), goal.cuda()), obj.cuda())
    assert gpu.device.type == "cuda"
    _assert_same_pose(gpu.cpu(), cpu, atol=1e-9)


def test_mean_pose_is_the_mean_translation_and_the_nearest_rotation() -> None:
    import numpy as np

    from mani_assembly.frames import mean_pose

    def about_z(angle: float, x: float) -> np.ndarray:
        m = np.eye(4)
        m[:2, :2] = [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]
        m[0, 3] = x
        return m

    np.testing.assert_allclose(mean_pose([about_z(0.1, 0.002), about_z(-0.1, -0.002)]), np.eye(4), atol=1e-12)
    mean = mean_pose([about_z(0.0, 0.0), about_z(0.2, 0.003), about_z(0.4, 0.006)])
    np.testing.assert_allclose(mean, about_z(0.2, 0.003), atol=1e-12)
    assert np.isclose(np.linalg.det(mean[:3, :3]), 1.0)
    one = about_z(0.3, 0.01)
    assert np.array_equal(mean_pose([one]), one)
