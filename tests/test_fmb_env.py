"""FMBPegInsert-v1: spaces, errors, determinism, seed semantics, success, and real insertions."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest
import torch

from mani_assembly.cad.fmb import PEG_NAMES
from mani_assembly.control.motion_tracking import MotionTracker, track_until_success
from mani_assembly.envs.fmb_peg_insert import SUCCESS_DEPTH
from mani_assembly.envs.insertion.env import GUIDED_INSIDE_FRACTION


def test_spaces_and_shapes(make_env):
    env = make_env()
    obs, info = env.reset(seed=1)
    assert env.action_space.shape == (6,)
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    assert obs.shape == (1, env.observation_space.shape[-1])
    for key, shape in (("board_pose", (1, 7)), ("insertion_axis", (1, 3)), ("goal_pose", (1, 7))):
        assert tuple(info[key].shape) == shape
    assert info["path"].shape[0] == 1 and info["path"].shape[2] == 7
    axis = info["insertion_axis"][0]
    assert torch.linalg.norm(axis).item() == pytest.approx(1.0, abs=1e-5)
    # the path is a straight line along the insertion axis ending at the goal
    path = info["path"][0]
    steps = path[1:, :3] - path[:-1, :3]
    assert torch.allclose(steps / steps.norm(dim=1, keepdim=True), axis.expand_as(steps), atol=1e-4)
    assert torch.allclose(path[-1, :3], info["goal_pose"][0, :3], atol=1e-6)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert reward.shape == (1,) and terminated.shape == (1,) and "depth" in info


def test_state_dict_observation(make_env):
    env = make_env(obs_mode="state_dict")
    obs, _ = env.reset(seed=0)
    extra = obs["extra"]
    for key, dim in (("peg_pose", 7), ("peg_vel", 6), ("goal_pose", 7), ("insertion_axis", 3)):
        assert extra[key].shape == (1, dim)
    assert "qpos" in obs["agent"]


def test_unknown_names_raise_clear_errors():
    with pytest.raises(ValueError, match="peg 'hex' is not one of: rectangle, round, oval, hexagon"):
        gym.make("FMBPegInsert-v1", peg="hex")
    with pytest.raises(ValueError, match="robot_uids 'ur5' is not one of: panda, floating_panda_gripper, xarm7"):
        gym.make("FMBPegInsert-v1", robot_uids="ur5")


def test_nan_action_is_rejected_and_the_state_is_untouched(make_env):
    env = make_env()
    env.reset(seed=0)
    before = env.unwrapped.get_state().clone()
    for bad in (np.array([np.nan, 0, 0, 0, 0, 0]), np.array([0, 0, np.inf, 0, 0, 0])):
        with pytest.raises(ValueError, match="NaN or inf"):
            env.step(bad)
    assert torch.equal(env.unwrapped.get_state(), before)
    env.step(np.zeros(6))  # and the env still works


def test_seeded_determinism_over_50_steps(make_env):
    runs = []
    for _ in range(2):
        env = make_env(peg="three_prong")
        obs, _ = env.reset(seed=123)
        rng = np.random.default_rng(7)
        trace = [obs.clone()]
        for _ in range(50):
            obs, *_ = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
            trace.append(obs.clone())
        runs.append(torch.stack(trace))
    assert torch.equal(runs[0], runs[1])


def test_same_seed_same_instance_wherever_the_board_stands(make_env):
    env = make_env()
    u = env.unwrapped
    _, info_a = env.reset(seed=5)
    grasp_a, true_a = u.nominal_grasp.clone(), u.true_grasp.clone()
    depth_a = info_a["path"][0, 0, :3] - info_a["goal_pose"][0, :3]
    pose = [0.5, 0.1, 0.3, 0.7071068, 0.7071068, 0.0, 0.0]  # a side insertion
    _, info_b = env.reset(seed=5, options={"board_pose": pose})
    assert torch.allclose(info_b["board_pose"][0], torch.tensor(pose), atol=1e-6)
    assert torch.allclose(u.nominal_grasp, grasp_a) and torch.allclose(u.true_grasp, true_a)
    depth_b = info_b["path"][0, 0, :3] - info_b["goal_pose"][0, :3]
    assert depth_b.norm().item() == pytest.approx(depth_a.norm().item(), abs=1e-6)
    # the insertion axis is the board's -z: here world +y
    assert torch.allclose(info_b["insertion_axis"][0], torch.tensor([0.0, 1.0, 0.0]), atol=1e-5)
    _, info_c = env.reset(seed=6)
    assert not torch.allclose(u.nominal_grasp, grasp_a)


def test_grasp_and_noise_stay_within_their_bounds(make_env):
    env = make_env(grasp_angle_deg=30.0, pose_noise_pos=0.004, pose_noise_rot_deg=4.0)
    u = env.unwrapped
    top_down = torch.tensor([0.0, 1.0, 0.0, 0.0])
    for seed in range(20):
        env.reset(seed=seed)
        q = u.nominal_grasp[0, 3:]
        angle = 2 * torch.acos(torch.abs(torch.dot(q, top_down)).clamp(max=1.0))
        assert angle.item() <= np.deg2rad(30.0) + 1e-4
        diff = u.true_grasp[0, :3] - u.nominal_grasp[0, :3]
        assert diff.norm().item() <= 0.004 + 0.045 * np.deg2rad(4.0) + 1e-5


def test_success_is_depth_and_lateral_in_the_board_frame(make_env):
    env = make_env()
    u = env.unwrapped
    env.reset(seed=0)
    goal = u.goal_pose.clone()
    from mani_skill.utils.structs.pose import Pose

    u.peg.set_pose(Pose.create(goal))
    info = u.evaluate()
    assert bool(info["success"][0]) and info["depth"][0].item() == pytest.approx(0.025, abs=1e-5)
    beside = goal.clone()
    lateral = torch.cross(u.insertion_axis[0], torch.tensor([0.0, 0.0, 1.0]), dim=0)
    beside[0, :3] += 0.06 * lateral / lateral.norm().clamp(min=1e-6)  # as deep, but beside the hole
    u.peg.set_pose(Pose.create(beside))
    assert not bool(u.evaluate()["success"][0])


def _track(env, seed: int | None, steps: int = 100) -> dict:
    tracker = MotionTracker()
    if seed is not None:
        env.reset(seed=seed)
    tracker.reset()
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(tracker(env.unwrapped))
        if bool(terminated[0]) or bool(truncated[0]):
            break
    return info


@pytest.mark.parametrize("peg", ["hexagon", "three_prong", "round"])
def test_motion_tracker_inserts_without_noise(make_env, peg):
    env = make_env(peg=peg, pose_noise_pos=0.0, pose_noise_rot_deg=0.0)
    for seed in range(3):
        info = _track(env, seed)
        assert bool(info["success"][0]), (peg, seed, float(info["depth"][0]))


def test_panda_inserts_a_peg(make_env):
    env = make_env(peg="rectangle", robot_uids="panda", pose_noise_pos=0.0, pose_noise_rot_deg=0.0)
    info = _track(env, seed=2)
    assert bool(info["success"][0]), float(info["depth"][0])


def test_large_in_hand_error_blocks_blind_tracking(make_env):
    """A 4 mm lateral error is 8x the clearance: the tracker, blind to it, must not pass through the board."""
    from mani_skill.utils.structs.pose import Pose

    env = make_env(peg="hexagon", pose_noise_pos=0.0, pose_noise_rot_deg=0.0)
    u = env.unwrapped
    env.reset(seed=0)
    u.true_grasp[:, 0] += 0.004  # slide the peg 4 mm sideways in the hand (tool x is across the peg axis)
    u.grasp_joint._objs[0].set_pose_in_parent(Pose.create(u.true_grasp).sp)
    u.peg.set_pose(u.agent.tcp.pose * Pose.create(u.true_grasp))
    info = _track(env, seed=None, steps=60)
    assert 0.0 > info["depth"][0].item() > -0.003  # resting on the board surface, not through it
    assert not bool(info["success"][0])


@pytest.mark.parametrize("peg", PEG_NAMES)
def test_every_peg_loads_and_steps(make_env, peg):
    env = make_env(peg=peg)
    env.reset(seed=0)
    env.step(np.zeros(6))
    assert env.unwrapped.peg_names == [peg]


def test_guided_reset_starts_along_the_path_between_the_bound_and_the_pre_insertion_pose(make_env):
    env = make_env(reset_mode="guided", pose_noise_pos=0.0, pose_noise_rot_deg=0.0)
    u = env.unwrapped
    inside = GUIDED_INSIDE_FRACTION * SUCCESS_DEPTH
    fractions = {}
    for lower in (0.0, 0.5, 1.0):
        fs = []
        for seed in range(12):
            _, info = env.reset(seed=seed, options={"guided_lower_bound": lower})
            tip = u.peg_tip_in_board()[0]
            pre = float(torch.linalg.norm(info["path"][0, 0, :3] - info["board_pose"][0, :3]))
            assert abs(float(tip[0])) < 1e-3 and abs(float(tip[1])) < 1e-3  # on the path
            assert float(tip[2]) == pytest.approx(float(u.start_height[0]), abs=1e-4)
            fs.append((float(u.start_height[0]) + inside) / (pre + inside))
        fractions[lower] = fs
        assert min(fs) >= lower - 1e-5 and max(fs) <= 1.0 + 1e-5
    assert min(fractions[0.0]) < 0.5 and all(f == pytest.approx(1.0) for f in fractions[1.0])
    with pytest.raises(ValueError, match="guided_lower_bound must be in"):
        env.reset(seed=0, options={"guided_lower_bound": 1.5})
    with pytest.raises(ValueError, match="reset_mode 'random' is not one of: nominal, guided"):
        gym.make("FMBPegInsert-v1", reset_mode="random")


@pytest.mark.parametrize("noise_mode", ["in_hand", "observation"])
def test_a_guided_start_inside_the_hole_puts_the_true_peg_on_the_axis_whatever_the_error(make_env, noise_mode):
    """The path runs on past the entry: with the full 4 mm / 4 deg error the true peg still starts in the hole, clear
    of its walls, and a push along the axis completes the insertion."""
    env = make_env(reset_mode="guided", noise_mode=noise_mode)
    u = env.unwrapped
    options = {"guided_lower_bound": 0.0}
    inside = (s for s in range(400) if u.draw_grasp_noise_and_path([s], options)["start_height"][0] < -1e-3)
    seeds = list(itertools.islice(inside, 2))  # the first two seeds whose guided start is inside the hole
    assert len(seeds) == 2
    for seed in seeds:
        env.reset(seed=seed, options=options)
        tip = u.peg_tip_in_board()[0]
        assert np.hypot(float(tip[0]), float(tip[1])) < 2e-4 and float(tip[2]) < -1e-3  # inside, on the axis
        push = u.insertion_axis[0].cpu().numpy()
        for _ in range(10):
            _, _, _, _, info = env.step(np.concatenate([0.3 * push, np.zeros(3)]))
        assert bool(info["success"][0])


def test_nominal_reset_starts_at_the_pre_insertion_pose(make_env):
    env = make_env()
    _, info = env.reset(seed=3)
    u = env.unwrapped
    pre = float(torch.linalg.norm(info["path"][0, 0, :3] - info["board_pose"][0, :3]))
    assert float(u.start_height[0]) == pytest.approx(pre, abs=1e-6)


def _press_on_rim(env, steps: int = 70) -> tuple[float, float]:
    """Hold the part 4 mm off its nominal grasp and track: it lands on the rim; returns settled force and depth."""
    from mani_skill.utils.structs.pose import Pose

    from mani_assembly.sim.contacts import contact_wrench

    u = env.unwrapped
    env.reset(seed=0)
    u.true_grasp[:, 0] += 0.004
    u.grasp_joint._objs[0].set_pose_in_parent(Pose.create(u.true_grasp).sp)
    u.peg.set_pose(u.agent.tcp.pose * Pose.create(u.true_grasp))
    tracker = MotionTracker()
    forces = []
    for _ in range(steps):
        env.step(tracker(u))
        forces.append(float(contact_wrench(u.scene, u.peg, u.agent.tcp.pose.p, 1 / u._sim_freq)[0, :3].norm()))
    return float(np.mean(forces[-10:])), float(u.evaluate()["depth"][0])


def test_admittance_bounds_the_contact_force_below_stiff_tracking(make_env):
    from mani_assembly.control.admittance import AdmittanceConfig

    off = _press_on_rim(make_env(pose_noise_pos=0.0, pose_noise_rot_deg=0.0, admittance=None))
    on = _press_on_rim(make_env(pose_noise_pos=0.0, pose_noise_rot_deg=0.0, admittance=AdmittanceConfig()))
    assert off[0] > 3.0 and 0.5 < on[0] < 0.6 * off[0], (on, off)  # measured: 2.0 N vs 6.0 N
    assert abs(on[1]) < 1e-3 and abs(off[1]) < 1e-3  # resting on the surface, not through it


def test_tracker_inserts_under_admittance(make_env):
    from mani_assembly.control.admittance import AdmittanceConfig

    env = make_env(peg="three_prong", pose_noise_pos=0.0, pose_noise_rot_deg=0.0, admittance=AdmittanceConfig())
    for seed in range(3):
        assert bool(_track(env, seed)["success"][0])


def test_dense_reward_is_shaping_by_potential_differences_plus_success(make_env):
    env = make_env(reward_mode="dense", pose_noise_pos=0.0, pose_noise_rot_deg=0.0)
    u = env.unwrapped
    env.reset(seed=3)
    idle = [float(env.step(torch.zeros(1, 6))[1][0]) for _ in range(3)]
    assert max(abs(r) for r in idle) < 0.1  # holding still earns (almost) nothing: no reward for lingering
    env.reset(seed=3)
    tracker = MotionTracker()
    tracker.reset()
    phi0, total = None, 0.0
    for _ in range(100):
        _, reward, terminated, _, info = env.step(tracker(u))
        phi0 = float(u._potential[0]) if phi0 is None else phi0
        total += float(reward[0])
        if terminated[0]:
            break
    assert bool(info["success"][0]) and float(reward[0]) >= 10.0
    # the shaping terms telescope: their sum is 10 * (phi_end - phi_after_first_step)
    assert total - 10.0 == pytest.approx(10.0 * (float(u._potential[0]) - phi0), abs=1e-3)
    assert 0.0 <= phi0 < float(u._potential[0]) <= 1.0


def test_reconfiguring_a_single_peg_task_does_not_change_its_episodes():
    """evaluate relies on this: with one peg, reconfiguration only rebuilds the same scene."""
    observations = []
    for freq in (1, 0):
        env = gym.make("FMBPegInsert-v1", peg="arch", robot_uids="floating_panda_gripper", reconfiguration_freq=freq)
        observations.append(torch.cat([env.reset(seed=s)[0] for s in range(3)]))
        env.close()
    assert torch.equal(observations[0], observations[1])


def test_observation_noise_hides_the_true_pose_and_in_hand_noise_moves_the_grasp(make_env):
    """``noise_mode``: the same seeded error, either in the grasp (true pose observed) or in the observed pose (grasp
    exact); what the wrappers and the motion tracker read is the observed pose in both cases."""
    from mani_assembly.frames import compose_poses

    in_hand = make_env(noise_mode="in_hand", obs_mode="state_dict")
    observed = make_env(noise_mode="observation", obs_mode="state_dict")
    obs_a, _ = in_hand.reset(seed=3)
    obs_b, _ = observed.reset(seed=3)
    a, b = in_hand.unwrapped, observed.unwrapped
    # in_hand: the controller's grasp is the planned one, the physical one carries the error; the true pose is seen
    assert not torch.allclose(a.true_grasp, a.nominal_grasp, atol=1e-5)
    assert torch.allclose(obs_a["extra"]["peg_pose"], a.held_part.pose.raw_pose)
    # observation: the grasp is exact (the planned grasp of in_hand), the controller's carries the same error
    assert torch.allclose(b.true_grasp, a.nominal_grasp, atol=1e-6)
    assert torch.allclose(b.nominal_grasp, a.true_grasp, atol=1e-6)
    seen = obs_b["extra"]["peg_pose"]
    assert torch.allclose(seen, compose_poses(b.agent.tcp.pose.raw_pose, b.nominal_grasp), atol=1e-6)
    error = torch.linalg.norm(seen[0, :3] - b.held_part.pose.raw_pose[0, :3]).item()
    assert 1e-4 < error <= 0.004 + 0.045 * np.deg2rad(4.0) + 1e-5
    assert torch.allclose(b.believed_object_pose().raw_pose, seen, atol=1e-6)
    # the shaping reads the observed pose, not the hidden true one
    assert b.shaping_potential().item() == pytest.approx(b.insertion.shaping_potential(seen).item())
    with pytest.raises(ValueError, match="noise_mode 'sensor' is not one of: in_hand, hidden, observation"):
        make_env(noise_mode="sensor")


def test_presets_set_the_board_and_paper_adds_a_lead_in(make_env):
    hard, paper = make_env(preset="hard").unwrapped, make_env(preset="paper").unwrapped
    assert (hard.preset, hard.clearance, hard.chamfer) == ("hard", 0.0005, 0.0)
    assert (paper.preset, paper.clearance, paper.chamfer) == ("paper", 0.0005, 0.002)
    assert make_env(preset="paper", chamfer=0.001).unwrapped.preset == "custom"
    with pytest.raises(ValueError, match="preset 'easy' is not one of: hard, paper"):
        make_env(preset="easy")


def test_motion_tracker_inserts_through_the_chamfer_without_noise(make_env):
    env = make_env(preset="paper", pose_noise_pos=0.0, pose_noise_rot_deg=0.0, peg="arch")
    for seed in range(2):
        env.reset(seed=seed)
        assert bool(track_until_success(env, 100)["success"][0])
