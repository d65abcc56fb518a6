"""What makes a control step cheaper changes no number: the contact wrench, the cached grasp inverse, the poses a step
reads once, and the IK's single-threaded BLAS give what the plain computations give, bit for bit."""

from __future__ import annotations

import numpy as np
import torch

from mani_assembly.control.ik import _openblas_thread_controls, single_threaded_blas
from mani_assembly.control.motion_tracking import MotionTracker
from mani_assembly.envs.insertion.core import ActionConfig, InsertionCore
from mani_assembly.frames import invert_pose
from mani_assembly.sim.contacts import contact_wrench


def _wrench_point_by_point(scene, actor, reference: torch.Tensor, dt: float) -> np.ndarray:
    """The contact wrench as a plain loop over contact points (one CPU sub-scene, one env)."""
    wrench, ref = np.zeros((1, 6)), reference.numpy()
    entities = set(actor._objs)
    for contact in scene.sub_scenes[0].get_contacts():
        e0, e1 = contact.bodies[0].entity, contact.bodies[1].entity
        if e0 not in entities and e1 not in entities:
            continue
        sign = 1.0 if e0 in entities else -1.0
        for point in contact.points:
            f = sign * np.asarray(point.impulse) / dt
            wrench[0, :3] += f
            wrench[0, 3:] += np.cross(np.asarray(point.position) - ref[0], f)
    return wrench


def test_the_contact_wrench_is_the_sum_over_contact_points_bit_for_bit(make_env):
    env = make_env(preset="paper")  # the in-hand error makes the tracker's peg meet the lead-in
    u = env.unwrapped
    env.reset(seed=3)
    tracker, touched = MotionTracker(), 0
    for _ in range(40):
        env.step(tracker(u))
        tcp = u.agent.tcp.pose.p
        fast = contact_wrench(u.scene, u.held_part, tcp, 1.0 / u._sim_freq).numpy()
        slow = _wrench_point_by_point(u.scene, u.held_part, tcp, 1.0 / u._sim_freq)
        assert np.array_equal(fast, slow.astype(np.float32))
        touched += bool(np.abs(slow).max() > 0)
    assert touched >= 3, "the tracker must reach contact for the check to mean something"


def test_the_grasp_inverse_is_recomputed_after_every_write_of_the_nominal_grasp():
    core = InsertionCore(2, torch.device("cpu"), ActionConfig(), control_freq=25, sim_freq=250)
    core.nominal_grasp[:] = torch.tensor([0.0, 0.0, 0.045, 0.0, 1.0, 0.0, 0.0])
    assert torch.equal(core.nominal_grasp_inverse(), invert_pose(core.nominal_grasp))
    core.nominal_grasp[1] = torch.tensor([0.01, 0.0, 0.04, 0.7071068, 0.0, 0.7071068, 0.0])  # in place
    assert torch.equal(core.nominal_grasp_inverse(), invert_pose(core.nominal_grasp))
    core.nominal_grasp = torch.tensor([[0.0, 0.02, 0.05, 1.0, 0.0, 0.0, 0.0]]).repeat(2, 1)  # replaced
    assert torch.equal(core.nominal_grasp_inverse(), invert_pose(core.nominal_grasp))


def test_a_step_observes_what_fresh_reads_observe_and_keeps_no_pose_after_it(make_env):
    for noise_mode in ("in_hand", "observation"):
        env = make_env(obs_mode="state_dict", reward_mode="dense", noise_mode=noise_mode)
        u = env.unwrapped
        env.reset(seed=1)
        generator = torch.Generator().manual_seed(1)
        for _ in range(5):
            obs, *_ = env.step(torch.rand((1, 6), generator=generator) * 2 - 1)
            assert u._sim_poses is None
            fresh = u.get_obs(unflattened=True)  # outside a step: every pose read again
            for part in ("agent", "extra"):
                for key, value in obs[part].items():
                    assert torch.equal(value, fresh[part][key]), key
            assert torch.equal(u.evaluate()["depth"], u.insertion.evaluate(u.held_part.pose.raw_pose)["depth"])


def test_single_threaded_blas_restores_the_thread_count():
    controls = _openblas_thread_controls()
    before = [get() for get, _ in controls]
    with single_threaded_blas():
        assert all(get() == 1 for get, _ in controls)
    assert [get() for get, _ in controls] == before
