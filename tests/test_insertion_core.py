"""The shared insertion core: a new instance at every reset, the interface, and the core's laws without a simulator."""

from __future__ import annotations

import pytest
import torch
from mani_skill.utils.geometry.rotation_conversions import axis_angle_to_quaternion, quaternion_multiply
from mani_skill.utils.structs.pose import Pose

from mani_assembly.envs.insertion.core import ActionConfig, InsertionCore
from mani_assembly.envs.insertion.interface import InsertionTask


def test_every_reset_draws_a_new_instance_reproducibly_from_the_first_seed(make_env):
    def instances():
        env = make_env(peg="round")
        u = env.unwrapped
        env.reset(seed=3)
        out = [torch.cat([u.true_grasp[0], u.board_pose[0], u.path_poses[0, 0]])]
        for _ in range(4):
            env.reset()
            out.append(torch.cat([u.true_grasp[0], u.board_pose[0], u.path_poses[0, 0]]))
        return out

    first, second = instances(), instances()
    assert all(torch.equal(a, b) for a, b in zip(first, second)), "the same first seed must give the same instances"
    distinct = {tuple(round(v, 6) for v in x.tolist()) for x in first}
    assert len(distinct) == 5, "every reset without a seed must draw a new grasp, error, board and path"


def test_the_peg_task_implements_the_insertion_interface(make_env):
    env = make_env()
    env.reset(seed=0)
    u = env.unwrapped
    assert isinstance(u, InsertionTask)
    assert u.peg is u.held_part
    assert torch.equal(u.peg_velocity(), u.held_part_velocity())


def _core(admittance=None) -> InsertionCore:
    return InsertionCore(2, torch.device("cpu"), ActionConfig(admittance=admittance), control_freq=25, sim_freq=250)


def _instance(core: InsertionCore) -> Pose:
    goal = torch.tensor([[0.5, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0], [0.4, 0.1, 0.3, 0.7071068, 0.7071068, 0.0, 0.0]])
    axis = torch.tensor([[0.0, 0.0, -1.0], [0.0, 2.0, 0.0]])  # not unit: the core normalises it
    grasp = torch.tensor([[0.0, 0.0, 0.045, 0.0, 1.0, 0.0, 0.0]]).expand(2, 7)
    zero = torch.zeros((2, 3))
    return core.set_instance(
        torch.arange(2),
        goal,
        axis,
        torch.tensor([0.03, 0.02]),
        torch.tensor([0.05, 0.08]),
        torch.tensor([0.05, 0.04]),
        grasp,
        zero,
        zero,
    )


def test_the_path_runs_from_pre_before_the_entry_to_the_goal_along_the_axis():
    core = _core()
    tcp = _instance(core)
    axis = core.insertion_axis
    assert torch.allclose(torch.linalg.norm(axis, dim=1), torch.ones(2))
    start, end = core.path_poses[:, 0, :3], core.path_poses[:, -1, :3]
    assert torch.allclose(end, core.goal_pose[:, :3])
    assert torch.allclose(torch.linalg.norm(end - start, dim=1), torch.tensor([0.08, 0.10]), atol=1e-6)
    # the tool starts where the nominal grasp puts the part start_height before the entry
    part = tcp * Pose.create(core.nominal_grasp)
    depth, lateral = core.depth_and_lateral(part.raw_pose)
    assert torch.allclose(depth, -torch.tensor([0.05, 0.04]), atol=1e-6)
    assert torch.allclose(lateral, torch.zeros(2), atol=1e-6)


def test_success_needs_depth_lateral_and_orientation():
    core = _core()
    _instance(core)
    core.success_angle[:] = 0.1
    goal = core.goal_pose.clone()
    assert core.evaluate(goal)["success"].all()
    shallow = goal.clone()
    shallow[:, :3] -= core.insertion_axis * 0.025  # 5 mm / -5 mm past the entry: only the first is deep enough
    assert core.evaluate(shallow)["success"].tolist() == [False, False]
    beside = goal.clone()
    beside[0, 0] += 0.006  # 6 mm off the axis
    assert core.evaluate(beside)["success"].tolist() == [False, True]
    turned = goal.clone()
    turn = axis_angle_to_quaternion(torch.tensor([[0.0, 0.0, 0.2], [0.0, 0.05, 0.0]]))
    turned[:, 3:] = quaternion_multiply(turn, goal[:, 3:])
    out = core.evaluate(turned)
    assert out["angle"].tolist() == pytest.approx([0.2, 0.05], abs=1e-4)
    assert out["success"].tolist() == [False, True]


def test_admittance_keeps_the_command_within_its_lead():
    from mani_assembly.control.admittance import AdmittanceConfig

    core = _core(AdmittanceConfig())
    tcp = _instance(core)
    core.reset_motion(torch.arange(2), tcp, tcp * Pose.create(core.nominal_grasp))
    target = core.object_target(torch.ones((2, 6)), tcp)
    believed = core.believed_object_pose(tcp)
    assert torch.all(torch.linalg.norm(target.p - believed.p, dim=1) <= 0.01 + 1e-6)


def test_shaping_potential_is_one_at_the_goal_and_lower_at_the_start():
    core = _core()
    _instance(core)
    at_goal = core.shaping_potential(core.goal_pose)
    at_start = core.shaping_potential(core.path_poses[:, 0])
    assert at_goal.tolist() == pytest.approx([1.0, 1.0], abs=1e-5)
    assert torch.all(at_start < at_goal) and torch.all(at_start >= 0.0)
    assert torch.isnan(core.potential).all()  # the first step of an episode gets no shaping term
