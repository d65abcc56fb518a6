"""The hybrid controller: tracking until stuck, then the policy, on the real simulator."""

from __future__ import annotations

import gymnasium as gym
import torch
from mani_skill.utils.structs.pose import Pose

from mani_assembly.control.hybrid import POLICY, HybridController
from mani_assembly.wrappers import EquivariantWrapper


def _oracle(obs: torch.Tensor) -> torch.Tensor:
    """A hand-written policy on equivariant observations: centre the tip over the hole axis, then push down."""
    lateral = obs[:, :2]
    centred = torch.linalg.vector_norm(lateral, dim=1, keepdim=True) < 2e-4
    down = torch.where(centred, torch.full_like(lateral[:, :1], -0.5), torch.full_like(lateral[:, :1], 0.2))
    return torch.cat([-lateral / 0.004, down, torch.zeros_like(obs[:, :3])], dim=1)


def _run(controller, env, steps=120):
    obs, _ = env.reset(seed=0)
    base = env.unwrapped
    base.true_grasp[:, 0] += 0.003  # the part sits 3 mm off its nominal grasp: blind tracking lands on the rim
    base.grasp_joint._objs[0].set_pose_in_parent(Pose.create(base.true_grasp).sp)
    base.peg.set_pose(base.agent.tcp.pose * Pose.create(base.true_grasp))
    obs = env.observation()
    controller.reset()
    modes = []
    for _ in range(steps):
        action = controller(env, obs)
        modes.append(int(controller.mode[0]))
        obs, _, terminated, _, info = env.step(action)
        if bool(terminated[0]):
            break
    return info, modes


def test_hybrid_switches_to_the_policy_when_stuck_and_inserts():
    env = EquivariantWrapper(
        gym.make(
            "FMBPegInsert-v1",
            peg="hexagon",
            robot_uids="floating_panda_gripper",
            pose_noise_pos=0.0,
            pose_noise_rot_deg=0.0,
        )
    )
    info, modes = _run(HybridController(_oracle), env)
    assert POLICY in modes, "never handed over to the policy"
    assert modes[0] != POLICY  # it starts with motion tracking
    assert bool(info["success"][0]), float(info["depth"][0])
    env.close()
