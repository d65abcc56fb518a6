"""Assembly-v1 where the sub-assembly really is, not where the plan put it: each insertion's goal is located on the
parts it mates with (a top beam on two posts: between them), the holding arm's regrasp closes where the plan grasps
the part, and the equivariant observation's frame moves with the goal."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from mani_skill.utils.structs.pose import Pose

import mani_assembly.envs  # noqa: F401
from mani_assembly.control.motion_tracking import MotionTracker
from mani_assembly.evaluation.controllers import Controller
from mani_assembly.evaluation.rollout import assembly_tracking
from mani_assembly.frames import pose_matrix
from mani_assembly.plans.steps import resolve_step_plan, step_anchors, step_scene
from mani_assembly.protocol import env_pose_noise
from mani_assembly.wrappers import EquivariantWrapper

ZERO_NOISE = dict(pose_noise_pos=0.0, pose_noise_rot_deg=0.0)
PHASE_3 = "ppo:baselines/checkpoints/assembly_finetune/equiv_guided_seat3.pt"


def test_a_step_is_located_on_its_held_part_or_else_on_the_parts_it_meets():
    beams, drone = resolve_step_plan("beams", None), resolve_step_plan("drone", None)
    anchors = [step_anchors(str(beams.path), s.index) for s in beams.steps]
    assert anchors == [("base_beam",), ("base_beam",), ("post_left", "post_right"), ("post_left",)]
    anchors = {s.moving: step_anchors(str(drone.path), s.index) for s in drone.steps}
    assert anchors == {
        **{f"arm_{d}": ("hub",) for d in ("north", "south", "west", "east")},
        **{f"prop_{d}": (f"arm_{d}",) for d in ("north", "south", "west", "east")},
    }
    block = resolve_step_plan("plumber_block", None)  # the cap meets its base and the shaft: its base locates it
    assert [step_anchors(str(block.path), s.index) for s in block.steps] == [("base",)] * 4


def _run_to_insertion(env, step: int, act) -> None:
    """Run the script until step ``step``'s insertion starts, ``act(base)`` inserting before it."""
    base = env.unwrapped
    for _ in range(4000):
        if base.inserting and int(base.current_step) == step:
            return
        _, _, terminated, truncated, _ = env.step(act(base) if base.inserting else torch.zeros((1, 6)))
        assert not (bool(terminated) or bool(truncated)), base.report()["failure"]
    raise AssertionError(f"step {step} was not reached")


def _tracker():
    tracker = MotionTracker(assembly_tracking())

    def act(base):
        if base.insertion_started:
            tracker.reset()
        return tracker(base)

    return act


def test_the_top_beam_goal_lies_between_the_posts_and_the_frame_follows_it():
    """At the top beam's insertion the goal is the mean of the goals the two seated posts imply, not the base beam's;
    then the joint moves 1 mm with the sub-assembly and the observed pose moves 1 mm the other way in the frame."""
    env = gym.make("Assembly-v1", assembly="beams", **ZERO_NOISE)
    base = env.unwrapped
    env.reset(seed=0)
    _run_to_insertion(env, 2, _tracker())
    goal = step_scene(str(base.plan.path), 2, base.preset).goal

    def implied(part: str) -> np.ndarray:
        planned = base.assembled_pose[part] @ base.part_models.frame_in_cad[part]
        return pose_matrix(base.parts[part].pose) @ np.linalg.inv(planned) @ goal

    now = pose_matrix(base.goal_pose)
    posts = [implied("post_left")[:3, 3], implied("post_right")[:3, 3]]
    np.testing.assert_allclose(now[:3, 3], np.mean(posts, axis=0), atol=2e-6)
    assert np.linalg.norm(now[:3, 3] - implied("base_beam")[:3, 3]) > 1e-5  # the posts seated off their plan

    wrapper = EquivariantWrapper(env)
    wrapper._on_reset()
    before = wrapper.observation()[0, :3].clone()
    shift = torch.tensor([[0.001, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]])
    base.insertion.move_instance(Pose.create(shift))
    after = wrapper.observation()[0, :3]
    assert abs(float(torch.linalg.norm(after - before)) - 0.001) < 2e-5
    env.close()


def _holder_grasp_error_mm(regrasp_at_part: bool) -> float:
    """The stool under the physical error, seed 2, phase 3 inserting the stretcher 2 mm deeper than planned: how
    far the holding arm's grasp on the stretcher, after its regrasp, is from the plan's grasp on it."""
    runner = Controller(PHASE_3, assembly_tracking())
    env = runner.wrap(gym.make("Assembly-v1", assembly="stool", **env_pose_noise(1.0), regrasp_at_part=regrasp_at_part))
    base = env.unwrapped
    obs, _ = env.reset(seed=2)
    for _ in range(4000):
        if base.inserting and int(base.current_step) == 1:
            break
        if base.insertion_started:
            runner.reset(2000 + int(base.current_step))
            env._on_reset()
            obs = env.observation()
        obs, _, terminated, truncated, _ = env.step(runner(env, obs) if base.inserting else torch.zeros((1, 6)))
        assert not (bool(terminated) or bool(truncated)), base.report()["failure"]
    step = base.plan.steps[1]
    mesh = pose_matrix(base.parts[step.held].pose) @ np.linalg.inv(base.part_models.frame_in_cad[step.held])
    tcp_in_part = np.linalg.inv(mesh) @ pose_matrix(base.arms[1].tcp.pose)
    assert base.report()["steps"][0]["depth_short_mm"] < -1.0  # the stretcher went on past its planned seat
    env.close()
    return 1e3 * float(np.linalg.norm(tcp_in_part[:3, 3] - step.grasp_held[:3, 3]))


def test_a_regrasp_closes_where_the_plan_grasps_the_part():
    """At the plan's joints the holding arm closed 1.9 mm along the rod from its planned grasp, where the next leg,
    seated, met its finger; moved with the part, it closes within 0.5 mm of it."""
    assert _holder_grasp_error_mm(True) < 0.5
    assert _holder_grasp_error_mm(False) > 1.0
