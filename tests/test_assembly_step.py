"""AssemblyStep-v1: every step of every shipped plan loads and steps, zero-noise tracking inserts, clear errors."""

from __future__ import annotations

import json
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch

import mani_assembly.envs  # noqa: F401
from mani_assembly.control.motion_tracking import track_until_success
from mani_assembly.envs.insertion.core import axis_of
from mani_assembly.envs.insertion.interface import InsertionTask
from mani_assembly.paths import tasks_dir
from mani_assembly.plans import load_plan
from mani_assembly.protocol import ASSEMBLY_NAMES, SEAT_TOLERANCE_M

ZERO_NOISE = dict(pose_noise_pos=0.0, pose_noise_rot_deg=0.0)


def _make(**kwargs):
    kwargs.setdefault("robot_uids", "floating_panda_gripper")
    return gym.make("AssemblyStep-v1", **kwargs)


@pytest.mark.parametrize("assembly", ASSEMBLY_NAMES)
def test_every_step_makes_resets_and_steps(assembly):
    for step in load_plan(assembly).steps:
        env = _make(assembly=assembly, step=step.index)
        obs, info = env.reset(seed=0)
        u = env.unwrapped
        assert isinstance(u, InsertionTask)
        assert info["moving"] == step.moving and info["step"] == step.index
        depth, lateral = u.insertion.depth_and_lateral(u.held_part.pose.raw_pose)
        assert float(depth[0]) < 0.0 and float(lateral[0]) < 0.006, (step.index, depth, lateral)  # before the joint
        for _ in range(2):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert obs.shape == (1, env.observation_space.shape[-1]) and torch.isfinite(obs).all()
        env.close()


@pytest.mark.parametrize(
    "assembly, step", [("beams", 3), ("stool", 1), ("plumber_block", 2), ("gamepad", 2), ("toy_car", 1), ("drone", 0)]
)
def test_zero_noise_motion_tracking_inserts(assembly, step):
    env = _make(assembly=assembly, step=step, **ZERO_NOISE)
    u = env.unwrapped
    env.reset(seed=1)
    info = track_until_success(env)
    assert bool(info["success"][0]), {k: float(v[0]) for k, v in info.items() if k in ("depth", "lateral", "angle")}
    assert float(info["depth"][0]) >= float(u.insertion.success_depth[0])
    env.close()


def test_the_paper_preset_bevels_every_joint_and_tracking_still_inserts():
    plan, paper = (
        _make(assembly="stool", step=0, **ZERO_NOISE),
        _make(assembly="stool", step=0, preset="paper", **ZERO_NOISE),
    )
    u, v = plan.unwrapped, paper.unwrapped
    for env in (plan, paper):
        env.reset(seed=1)
    assert (u.preset, v.preset) == ("plan", "paper") and v.collision_meta["lead_in_chamfer_m"] == 0.002
    # the part meets the bevelled opening 2 mm later: it travels 2 mm less inside the joint
    assert u.step_spec.engaged_m - v.step_spec.engaged_m == pytest.approx(0.002, abs=1e-4)
    info = track_until_success(paper)
    assert bool(info["success"][0]) and float(info["depth"][0]) >= float(v.insertion.success_depth[0])
    with pytest.raises(ValueError, match="preset 'hard' is not one of: plan, paper"):
        _make(assembly="stool", preset="hard")
    plan.close()
    paper.close()


def test_success_is_reached_at_the_goal_and_not_beside_the_joint():
    env = _make(assembly="drone", step=4, **ZERO_NOISE)
    u = env.unwrapped
    env.reset(seed=0)
    assert not bool(u.evaluate()["success"][0])
    goal = u.goal_pose.clone()
    assert bool(u.insertion.evaluate(goal)["success"][0])
    beside = goal.clone()
    beside[:, :3] += 0.003 * axis_of(goal, (1.0, 0.0, 0.0))  # 3 mm across the axis: beside the joint
    assert not bool(u.insertion.evaluate(beside)["success"][0])
    shallow = goal.clone()
    back = u.step_spec.engaged_m - float(u.insertion.success_depth[0]) + 0.0005  # 0.5 mm short of the depth
    shallow[:, :3] -= back * u.insertion_axis
    assert not bool(u.insertion.evaluate(shallow)["success"][0])
    env.close()


def test_the_seat_success_asks_the_full_depth_and_tracking_reaches_it():
    """success="seat": within 0.3 mm of the engaged length (what Assembly-v1's insertions ask), not the 1 cm of
    Table 2; zero-noise tracking seats the stool's 62 mm leg, deeper than the 1 cm success ever looks."""
    entry, seat = (_make(assembly="stool", step=1, success=mode, **ZERO_NOISE) for mode in ("1cm", "seat"))
    depths = []
    for env in (entry, seat):
        env.reset(seed=1)
        info = track_until_success(env)
        assert bool(info["success"][0])
        depths.append(float(info["depth"][0]))
    engaged = seat.unwrapped.step_spec.engaged_m
    assert float(entry.unwrapped.insertion.success_depth[0]) == pytest.approx(0.01)
    assert float(seat.unwrapped.insertion.success_depth[0]) == pytest.approx(engaged - SEAT_TOLERANCE_M)
    assert depths[0] < 0.02 and depths[1] >= engaged - SEAT_TOLERANCE_M > 0.06
    with pytest.raises(ValueError, match="success 'deep' is not one of: 1cm, seat"):
        _make(assembly="stool", success="deep")
    entry.close()
    seat.close()


def test_assembly_pose_option_places_the_plan_frame():
    env = _make(assembly="beams", step=0, **ZERO_NOISE)
    pose = [0.1, 0.2, 0.05, 0.7071068, 0.0, 0.7071068, 0.0]  # the plan turned 90 deg about y: a side insertion
    _, info = env.reset(seed=0, options={"assembly_pose": pose})
    assert np.allclose(info["assembly_pose"][0].numpy(), pose, atol=1e-5)
    assert abs(float(info["insertion_axis"][0, 2])) < 1e-5  # the plan's top-down insertion is now horizontal
    env.close()


def test_unknown_names_and_steps_raise_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="assembly 'dron' is not one of: beams, drone, gamepad"):
        _make(assembly="dron")
    with pytest.raises(ValueError, match=r"step 8 is not a step of 'drone': one of 0\.\.7 or 'all'"):
        _make(assembly="drone", step=8)
    with pytest.raises(ValueError, match="exactly one of assembly=<name> or plan=<plan folder>"):
        _make()
    with pytest.raises(FileNotFoundError, match="no plan at"):
        _make(plan=str(tmp_path / "nowhere"))


def test_a_malformed_plan_names_the_field(tmp_path):
    src = tasks_dir() / "beams"
    plan_dir = tmp_path / "beams"
    shutil.copytree(src, plan_dir)
    doc = json.loads((src / "plan.json").read_text())
    for key in ("collision", "parts_folder", "workcell"):  # keep relative paths valid from the copy
        if isinstance(doc.get(key), str):
            doc[key] = str((src / doc[key]).resolve())
    for part in doc["parts"]:
        part["mesh"] = str((src / part["mesh"]).resolve())
    del doc["steps"][1]["insertion_path"]
    (plan_dir / "plan.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=r"steps\[1\]"):
        _make(plan=str(plan_dir), step=1)


def test_a_plan_folder_works_like_its_name():
    by_name = _make(assembly="gamepad", step=3, **ZERO_NOISE)
    by_path = _make(plan=str(tasks_dir() / "gamepad"), step=3, **ZERO_NOISE)
    _, a = by_name.reset(seed=5)
    _, b = by_path.reset(seed=5)
    assert torch.allclose(a["goal_pose"], b["goal_pose"]) and torch.allclose(a["path"], b["path"])
    by_name.close()
    by_path.close()
