"""The equivariant wrapper's specification, as property tests on the real simulator."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from mani_skill.utils.structs.pose import Pose

from mani_assembly.wrappers import EquivariantWrapper, GlobalWrapper, clip_to_unit_balls


def _random_board_poses(n: int, seed: int) -> list[list[float]]:
    """Board poses with hole axes in every direction (top-down, sideways, upside down), high enough that the free
    gripper below an upside-down board stays clear of the ground."""
    rng = np.random.default_rng(seed)
    poses = [[0.5, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0], [0.5, 0.0, 0.5, 0.0, 1.0, 0.0, 0.0]]  # +z up, +z down
    while len(poses) < n:
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        poses.append([*rng.uniform([0.4, -0.2, 0.45], [0.6, 0.2, 0.6]), *q])
    return poses


def _make(wrapper, peg="three_prong"):
    env = gym.make("FMBPegInsert-v1", peg=peg, robot_uids="floating_panda_gripper")
    return wrapper(env)


def _relative_peg_pose(env) -> torch.Tensor:
    base = env.unwrapped
    return (Pose.create(base.board_pose).inv() * base.peg.pose).raw_pose


def test_equivariant_observations_agree_across_board_poses():
    env = _make(EquivariantWrapper)
    observations = [env.reset(seed=11, options={"board_pose": p})[0] for p in _random_board_poses(6, 0)]
    for obs in observations[1:]:
        assert torch.allclose(obs, observations[0], atol=1e-5), (obs - observations[0]).abs().max()
    env.close()


def test_global_observations_differ_across_board_poses():
    env = _make(GlobalWrapper)
    a = env.reset(seed=11, options={"board_pose": _random_board_poses(3, 0)[1]})[0]
    b = env.reset(seed=11, options={"board_pose": _random_board_poses(3, 0)[2]})[0]
    assert (a - b).abs().max() > 0.05
    env.close()


def test_equivariant_actions_move_the_part_alike_relative_to_the_board():
    """The same equivariant actions give the same part displacement relative to the board within 1 mm (10 steps)."""
    env = _make(EquivariantWrapper)
    rng = np.random.default_rng(3)
    # mostly sideways and turning, slowly towards the board: no contact within 10 steps
    drift = np.array([0.5, 0.3, -0.1, 0.2, -0.1, 0.3], dtype=np.float32)
    actions = (drift + rng.uniform(-0.2, 0.2, size=(10, 6))).astype(np.float32)
    finals = []
    for pose in _random_board_poses(4, 1):
        env.reset(seed=4, options={"board_pose": pose})
        start = _relative_peg_pose(env)
        for a in actions:
            env.step(a)
        finals.append((_relative_peg_pose(env), start))
    ref_end, ref_start = finals[0]
    assert torch.linalg.norm(ref_end[0, :3] - ref_start[0, :3]) > 0.01  # it really moved
    for end, start in finals[1:]:
        assert torch.allclose(start, ref_start, atol=1e-5)
        assert torch.linalg.norm(end[0, :3] - ref_end[0, :3]) < 1e-3
        angle = 2 * torch.acos(torch.abs((end[0, 3:] * ref_end[0, 3:]).sum()).clamp(max=1.0))
        assert angle < np.deg2rad(0.5)
    env.close()


def test_spaces_and_action_clipping():
    env = _make(EquivariantWrapper, peg="hexagon")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (1, 15) and env.single_observation_space.shape == (15,)
    assert env.single_action_space.shape == (6,)
    clipped = clip_to_unit_balls(torch.tensor([[3.0, 0.0, 4.0, 0.1, 0.0, 0.0]]))
    assert torch.allclose(clipped, torch.tensor([[0.6, 0.0, 0.8, 0.1, 0.0, 0.0]]))
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(np.full(6, np.nan))
    env.close()
