"""Assembly-v1: the script compiled from a plan, a real first step of beams (pick, transit, insert, release), whole
zero-error rollouts of the drone and the toy car, a forced grasp miss reported as such, and clear errors for bad names
and a plan without its fixtures."""

from __future__ import annotations

import hashlib
import shutil

import gymnasium as gym
import numpy as np
import pytest
import sapien
import torch
from mani_skill.utils.structs.pose import Pose

import mani_assembly.envs  # noqa: F401
from mani_assembly.control.motion_tracking import MotionTracker
from mani_assembly.envs.assembly.operations import OPERATION_RUNS
from mani_assembly.envs.assembly.script import REHOLD, compile_script, interpolate_joints, joint_targets
from mani_assembly.envs.insertion.interface import InsertionTask
from mani_assembly.evaluation.rollout import assembly_tracking, results_document
from mani_assembly.paths import tasks_dir
from mani_assembly.plans import load_plan
from mani_assembly.sim.fixtures import load_part_pieces

ZERO_NOISE = dict(pose_noise_pos=0.0, pose_noise_rot_deg=0.0)


def _run(env, until, max_steps: int = 3000):
    """Step with the assembly tracker during insertions (zero actions elsewhere) until ``until(env)`` or the end."""
    base = env.unwrapped
    tracker = MotionTracker(assembly_tracking())
    for _ in range(max_steps):
        if base.insertion_started:
            tracker.reset()
        action = tracker(base) if base.inserting else torch.zeros((1, 6))
        _, _, terminated, truncated, info = env.step(action)
        if until(base) or bool(terminated) or bool(truncated):
            return info
    raise AssertionError("the rollout neither ended nor reached the condition")


@pytest.mark.parametrize("assembly", ["beams", "stool", "drone"])
def test_script_follows_the_plan(assembly):
    plan = load_plan(assembly)
    script = compile_script(plan)
    moves = [op for op in script if op.kind == "move"]
    regrasps = sum(1 for s in plan.steps for seg in s.segments if (seg.arm, seg.kind) == ("holder", "approach"))
    planned = len(plan.setup) + sum(1 for s in plan.steps for seg in s.segments if seg.kind != "insert")
    assert len(moves) == planned + regrasps and sum(op.segment == REHOLD for op in moves) == regrasps
    assert [op.part for op in script if op.kind == "insert"] == [s.moving for s in plan.steps]
    carrying = {"inserter": None, "holder": None}
    for op in script:  # every move carries what its plan segment says: the grasps and releases in between are right
        if op.kind == "grasp":
            assert carrying[op.arm] is None
            carrying[op.arm] = op.part
        elif op.kind == "release":
            assert carrying[op.arm] == op.part
            carrying[op.arm] = None
        elif op.kind == "move":
            assert carrying[op.arm] == op.part, (op.arm, op.segment, op.step)
        elif op.kind == "insert":
            step = plan.steps[op.step]
            assert carrying == {"inserter": step.moving, "holder": step.held}
    assert script[-1].kind == "retreat" and carrying["inserter"] is None
    assert {op.kind for op in script} == set(OPERATION_RUNS)  # every kind compiled has its state, and no other


def test_interpolation_bounds_every_joint_step():
    waypoints = np.array([[0.0] * 7, [1.0, -0.5, 0, 0, 0, 0, 0.25], [1.0, 0.5, 0, 0, 0, 0, 0.25]])
    targets = interpolate_joints(waypoints, 0.06, start=np.full(7, -0.1))
    steps = np.abs(np.diff(np.concatenate([np.full((1, 7), -0.1), targets]), axis=0))
    assert steps.max() <= 0.06 + 1e-12
    np.testing.assert_allclose(targets[-1], waypoints[-1])


def test_a_path_is_held_at_its_corners_only():
    """The targets where a path turns (here 90 deg at the second waypoint, 6 deg at the third) are its corners."""
    waypoints = np.zeros((4, 7))
    waypoints[1, 0] = 0.6  # joint 0 out
    waypoints[2, :2] = [0.6, 0.6]  # then joint 1: a right angle
    waypoints[3, :2] = [0.66, 1.2]  # on nearly straight
    targets, corners = joint_targets(waypoints, 0.06)
    assert corners.tolist() == [10]
    np.testing.assert_allclose(targets[10], waypoints[1])
    np.testing.assert_allclose(targets, interpolate_joints(waypoints, 0.06))
    _, from_start = joint_targets(waypoints[1:], 0.06, start=waypoints[0])  # a start before the first waypoint
    assert from_start.tolist() == [9]


@pytest.mark.parametrize("preset", ["plan", "paper"])
def test_beams_first_step_picks_inserts_and_releases(preset):
    env = gym.make("Assembly-v1", assembly="beams", preset=preset, **ZERO_NOISE)
    base = env.unwrapped
    _, info = env.reset(seed=0)
    if preset == "paper":  # the held part's holes are bevelled: more pieces than the plan's sharp ones
        sharp, _ = load_part_pieces(base.plan)
        held_name = base.plan.steps[0].held
        assert len(base.part_pieces[held_name]) > len(sharp[held_name])
    assert isinstance(base, InsertionTask)
    moving = base.plan.steps[0].moving
    start = base.parts[moving].pose.p.clone()
    info = _run(env, lambda b: b.operation is not None and b.operation.kind == "move" and b.operation.step == 1)
    report = base.report()
    assert report["failure"] is None, report["failure"]
    assert report["steps"][0]["success"] and report["steps"][0]["depth_short_mm"] < 0.3
    assert int(info["steps_done"][0]) == 1 and not bool(info["success"][0])
    # the part really travelled from its fixture to the sub-assembly held by the other arm, and was let go
    assert float(torch.linalg.norm(base.parts[moving].pose.p - start)) > 0.1
    assert base.grips[0] is None and base.carried[0] is None and moving in base.welds
    held = base.parts[base.plan.steps[0].held]
    assert base.carried[1] == base.plan.steps[0].held and float(held.pose.p[0, 2]) > 0.1  # lifted, in the air
    env.close()


def test_a_seated_part_is_held_where_it_seated():
    """The last action of an insertion pushes 1 cm on into the seat; once seated, the inserting arm holds where it
    is, not where that action asked (without this, measured here: 0.017 rad ahead; on the drone under the error the
    hub then jumped 25 mm when the holding arm let go to regrasp it)."""
    env = gym.make("Assembly-v1", assembly="beams", **ZERO_NOISE)
    base = env.unwrapped
    env.reset(seed=0)
    tracker, info = MotionTracker(assembly_tracking()), None
    for _ in range(3000):
        op = base.operation
        if base.failure or (op is not None and op.kind == "release" and op.arm == "inserter"):
            break
        if base.insertion_started:
            tracker.reset()
        action = torch.zeros((1, 6))
        if base.inserting:
            deep = info is not None and float(info["depth"][0]) > base.engaged - 0.003
            action = torch.cat([base.insertion_axis.float(), torch.zeros((1, 3))], dim=1) if deep else tracker(base)
        _, _, _, _, info = env.step(action)
    assert base.report()["steps"][0]["success"], base.failure
    assert float(np.abs(base.q_target[0] - base.arm_q(0)).max()) < 0.005
    env.close()


def test_a_stalled_insertion_reports_where_the_seated_parts_stand():
    """Step 0 seated by the tracker, step 1 left without a push: ``insertion_stuck`` at step 1, and the report says
    where the one seated part stands against its planned pose (relative to the first part), and of no other part."""
    env = gym.make("Assembly-v1", assembly="beams", insertion_horizon=60, **ZERO_NOISE)
    base = env.unwrapped
    env.reset(seed=0)
    tracker = MotionTracker(assembly_tracking())
    for _ in range(3000):
        if base.insertion_started:
            tracker.reset()
        pushing = base.inserting and base.current_step == 0
        _, _, terminated, truncated, _ = env.step(tracker(base) if pushing else torch.zeros((1, 6)))
        if bool(terminated) or bool(truncated):
            break
    report = base.report()
    assert (report["failure"]["step"], report["failure"]["reason"]) == (1, "insertion_stuck"), report["failure"]
    seated = report["seated_errors"]
    assert set(seated) == {base.plan.steps[0].moving}, seated
    assert seated[base.plan.steps[0].moving]["position_mm"] < 1.0, seated
    env.close()


@pytest.mark.parametrize("assembly, seed", [("drone", 0), ("toy_car", 1), ("stool", 0)])
def test_a_whole_assembly_completes_at_zero_error(assembly, seed):
    """Zero in-hand error, the assembly tracker, gravity on every carried part, and any transit contact the plan
    does not expect fails the run: every part seated, all within 1 mm of its assembled pose. The drone and the toy car
    jammed at the entry 5-7 mm off the axis while the tracker's contact mode turned on before any contact
    (tests/test_tracker_stall.py); under gravity the drone's fifth insertion stalled 4.2 mm off while its welded arms
    hung a degree off their seats; the toy car's transfer drove a finger into the chassis (83 N) until the planner kept
    a transit clearance, and the stool's fully opened holding finger touched the inserting hand at a regrasp (13-16 N)
    until the regrasp opened each finger 30 mm."""
    env = gym.make("Assembly-v1", assembly=assembly, **ZERO_NOISE)  # transit_contacts="fail", the default
    base = env.unwrapped
    env.reset(seed=seed)
    _run(env, lambda b: False)
    report = base.report()
    assert report["whole_success"], report["failure"]
    assert max(e["position_mm"] for e in report["final_errors"].values()) < 1.0, report["final_errors"]
    weightless = [
        name
        for name, part in base.parts.items()
        if part._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent).disable_gravity
    ]
    assert weightless == []
    env.close()


def test_a_seed_gives_the_same_rollout_whatever_ran_before_it():
    """The drone's seed 2 run alone and run after seed 0 in the same env: the same rollout to the last digit. Before
    every reset rebuilt the scene, PhysX's contact state carried over, the parts settled in their fixtures a few
    micrometres differently, and every seat depth differed (one insertion took 20 control steps against 29)."""

    def rollout(env, seed: int) -> dict:
        env.reset(seed=seed)
        _run(env, lambda b: False)
        return env.unwrapped.report()

    alone = gym.make("Assembly-v1", assembly="drone", **ZERO_NOISE)
    first = rollout(alone, 2)
    alone.close()
    after = gym.make("Assembly-v1", assembly="drone", **ZERO_NOISE)
    rollout(after, 0)
    second = rollout(after, 2)
    after.close()
    assert first["whole_success"] and first["steps"] == second["steps"], (first["steps"], second["steps"])
    assert first["control_steps"] == second["control_steps"] and first["final_errors"] == second["final_errors"]


def _at_first_insertion(noise_mode: str) -> dict:
    """Beams with the default 4 mm / 4 deg error, run to the start of its first insertion: the grasps and poses."""
    env = gym.make("Assembly-v1", assembly="beams", noise_mode=noise_mode)
    base = env.unwrapped
    env.reset(seed=6)  # its first step's draw: 3.2 mm, 2.3 deg
    _run(env, lambda b: b.insertion_started)
    obs = base._get_obs_extra({})
    out = dict(
        closed=(Pose.create(base.closed_grasp).inv()).raw_pose,  # the part in the tool frame as the fingers closed
        true=base.true_grasp.clone(),
        nominal=base.nominal_grasp.clone(),
        observed=base.observed_held_pose().clone(),
        part=base.moving.pose.raw_pose.clone(),
        obs_part=obs["part_pose"].clone(),
        error_mm=1e3 * float(np.linalg.norm(base.noise[0][0])),
    )
    for _ in range(2):  # hold still: what the controllers see as the part's velocity
        env.step(torch.zeros((1, 6)))
    out["velocity"] = base.held_part_velocity().clone()
    env.close()
    return out


def _offset(a: torch.Tensor, b: torch.Tensor) -> tuple[float, float]:
    """Position (mm) and rotation (deg) between two raw poses."""
    dp = 1e3 * float(torch.linalg.norm(a[0, :3] - b[0, :3]))
    dot = float(torch.abs((a[0, 3:] * b[0, 3:]).sum()).clamp(max=1.0))
    return dp, float(np.rad2deg(2 * np.arccos(dot)))


def test_the_two_noise_readings_put_the_same_error_in_the_hand_or_in_the_eyes():
    in_hand, observation = _at_first_insertion("in_hand"), _at_first_insertion("observation")
    assert in_hand["error_mm"] > 2.0  # this seed's draw is large enough to tell the readings apart
    # in_hand: the part really moved in the hand; the controller believes the grasp as it closed and sees the truth
    assert _offset(in_hand["true"], in_hand["closed"])[0] > 1.0
    assert _offset(in_hand["nominal"], in_hand["closed"]) < (0.01, 0.01)
    assert torch.allclose(in_hand["observed"], in_hand["part"]) and torch.allclose(in_hand["obs_part"], in_hand["part"])
    # observation: the part stays where the fingers closed; the belief, and every observed pose, carry the error
    assert _offset(observation["true"], observation["closed"]) < (0.5, 0.5)
    assert _offset(observation["observed"], observation["part"])[0] > 1.0
    assert torch.allclose(observation["obs_part"], observation["observed"])
    # the same error: where in_hand moved the part is where observation believes it is (both in the tool frame)
    dp, deg = _offset(observation["nominal"], in_hand["true"])
    assert dp < 0.5 and deg < 0.5, (dp, deg)
    # the observed velocity is the part's motion, not the error over one control period (3 mm at 25 Hz: 0.08 m/s)
    for reading in (in_hand, observation):
        linear, angular = (float(torch.linalg.norm(v)) for v in reading["velocity"][0].split(3))
        assert linear < 0.02 and angular < 0.2, (linear, angular)
    with pytest.raises(ValueError, match="noise_mode 'both' is not one of: in_hand, hidden, observation"):
        gym.make("Assembly-v1", assembly="beams", noise_mode="both")


def test_a_missed_grasp_is_reported():
    env = gym.make("Assembly-v1", assembly="beams", **ZERO_NOISE)
    base = env.unwrapped
    moving = base.plan.steps[0].moving
    env.reset(seed=0, options={"miss_grasp": moving})  # the part waits 15 cm beside its fixture
    info = _run(env, lambda b: b.failure is not None)
    report = base.report()
    assert bool(info["fail"][0]) and not bool(info["success"][0])
    assert report["failure"]["reason"] == "grasp_missed" and report["failure"]["step"] == 0
    assert moving in report["failure"]["detail"] and report["steps"][0] == {
        "step": 0,
        "moving": moving,
        "success": False,
        "reason": "grasp_missed",
    }
    assert not report["whole_success"]
    with pytest.raises(ValueError, match="miss_grasp"):
        env.reset(seed=0, options={"miss_grasp": "no_such_part"})
    env.close()


def test_bad_names_give_clear_errors():
    with pytest.raises(ValueError, match="is not one of: beams"):
        gym.make("Assembly-v1", assembly="spaceship")
    with pytest.raises(ValueError, match="exactly one of"):
        gym.make("Assembly-v1")
    with pytest.raises(ValueError, match="one env per process"):
        gym.make("Assembly-v1", assembly="beams", num_envs=2)


def test_a_plan_without_its_fixture_file_is_refused(tmp_path):
    plan = load_plan("beams")
    folder = tmp_path / "beams"
    shutil.copytree(plan.path.parent, folder)
    shutil.copy(tasks_dir() / "workcell.json", tmp_path / "workcell.json")
    (folder / "fixtures" / "collision.json").unlink()
    with pytest.raises(FileNotFoundError, match=r"fixtures/collision.json not found"):
        gym.make("Assembly-v1", plan=str(folder))


def test_results_document_rates_steps_among_the_episodes_that_reached_them():
    ok = {"success": True, "reason": None}
    records = [
        {"seed": 0, "whole_success": True, "steps": [dict(ok), dict(ok)], "wall_s": 1.0, "sim_time_s": 10.0},
        {
            "seed": 1,
            "whole_success": False,
            "steps": [{"success": False, "reason": "grasp_missed"}, {"success": None, "reason": None}],
            "wall_s": 2.0,
            "sim_time_s": 5.0,
        },
    ]
    doc = results_document("beams", "motion_tracking", 1.0, 100, records, ["a", "b"])
    s = doc["summary"]
    assert s["whole_success"] == 1 and s["whole_rate"] == 0.5
    assert s["steps"][0]["reached"] == 2 and s["steps"][0]["rate"] == 0.5
    assert s["steps"][0]["failures"] == {"grasp_missed": 1}
    assert s["steps"][1]["reached"] == 1 and s["steps"][1]["rate"] == 1.0
    assert s["product_of_step_rates"] == 0.5
    lo, hi = s["whole_wilson95"]
    assert 0.0 < lo < 0.5 < hi < 1.0
    assert doc["checkpoint_sha256"] is None  # a scripted controller has no checkpoint


def test_results_document_pins_the_checkpoint_by_its_hash(tmp_path):
    checkpoint = tmp_path / "policy.pt"
    checkpoint.write_bytes(b"weights")
    records = [
        {
            "seed": 0,
            "whole_success": True,
            "steps": [{"success": True, "reason": None}],
            "wall_s": 1.0,
            "sim_time_s": 1.0,
        }
    ]
    doc = results_document("beams", f"ppo:{checkpoint}", 1.0, 100, records, ["a"])
    assert doc["checkpoint_sha256"] == hashlib.sha256(b"weights").hexdigest()
