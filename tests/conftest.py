"""Shared fixtures: seeded envs, built lazily and closed after use."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import mani_assembly.envs  # noqa: F401  (registers the tasks, as `import mani_skill.envs` does)


@pytest.fixture(autouse=True)
def _seed_everything():
    np.random.seed(0)
    torch.manual_seed(0)


@pytest.fixture
def make_env():
    made = []

    def _make(**kwargs):
        kwargs.setdefault("peg", "hexagon")
        kwargs.setdefault("robot_uids", "floating_panda_gripper")
        kwargs.setdefault("preset", "hard")  # the env tests were measured on the sharp board; the default is `paper`
        env = gym.make("FMBPegInsert-v1", **kwargs)
        made.append(env)
        return env

    yield _make
    for env in made:
        env.close()
