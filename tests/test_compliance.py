"""The compliance insertions get: the motion tracker's contact mode in the physics, and the remote centre's wiring."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import pytest
import torch
from mani_skill.utils.structs.pose import Pose

import mani_assembly.envs  # noqa: F401  (registers the tasks)
from mani_assembly.control.admittance import REMOTE_CENTRE, AdmittanceConfig
from mani_assembly.control.motion_tracking import MotionTracker, MotionTrackerConfig
from mani_assembly.envs.insertion.core import ActionConfig, InsertionCore


def _first_successes(tracker: MotionTracker, seeds, horizon: int = 100, peg: str = "hexagon") -> list[bool]:
    """The default protocol (``paper`` board, the physical error, floating gripper): first success per seed, the
    seeds run in order in one env as the evaluation runs them."""
    env = gym.make("FMBPegInsert-v1", peg=peg, robot_uids="floating_panda_gripper", obs_mode="none")
    outcomes = []
    for seed in seeds:
        env.reset(seed=seed)
        tracker.reset(seed)
        hit = False
        for _ in range(horizon):
            *_, info = env.step(tracker(env.unwrapped))
            if bool(info["success"][0]):
                hit = True
                break
        outcomes.append(hit)
    env.close()
    return outcomes


def test_the_contact_mode_lets_the_lead_in_slide_and_turn_the_part_in():
    """Hexagon seeds 0 and 1 of Table 1: the rigid tracker jams in the lead-in, tilted by the in-hand error; the same
    tracker that gives way laterally and rotationally once stalled inserts both."""
    rigid = MotionTracker(MotionTrackerConfig(comply_after_stall=False))
    assert _first_successes(rigid, [0, 1]) == [False, False]
    assert _first_successes(MotionTracker(), [0, 1]) == [True, True]


def test_in_contact_the_tracker_turns_the_part_as_a_wrist_ten_times_softer_would():
    """Round-peg tuning seeds where the part jams tilted in the bore: taking the wrist's give as it comes (gain 1)
    leaves it jammed; taken 10 times over (the default: 10 N m/rad made the remote centre's 1.0 N m/rad), the
    contact's moment turns it in."""
    as_it_comes = MotionTracker(MotionTrackerConfig(comply_rotation_gain=1.0))
    assert _first_successes(as_it_comes, [500102, 500107], peg="round") == [False, False]
    assert MotionTrackerConfig().comply_rotation_gain == 10.0
    assert _first_successes(MotionTracker(), [500102, 500107], peg="round") == [True, True]


def _core(admittance: AdmittanceConfig) -> tuple[InsertionCore, Pose]:
    """One env's core with the part 45 mm below the TCP (the FMB grasps' lever), straight down."""
    core = InsertionCore(1, torch.device("cpu"), ActionConfig(admittance=admittance), control_freq=25, sim_freq=250)
    grasp = torch.tensor([[0.0, 0.0, 0.045, 1.0, 0.0, 0.0, 0.0]])  # the TCP in the part frame
    zero = torch.zeros((1, 3))
    goal = torch.tensor([[0.5, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0]])
    down, length = torch.tensor([[0.0, 0.0, -1.0]]), torch.tensor([0.02])
    tcp = core.set_instance(torch.arange(1), goal, down, length, length, length, grasp, zero, zero)
    core.reset_motion(torch.arange(1), tcp, tcp * Pose.create(core.nominal_grasp))
    return core, tcp


@pytest.mark.parametrize("remote", [True, False], ids=["remote_centre", "tcp"])
def test_a_lateral_push_on_the_tip_slides_the_part_about_a_remote_centre_and_turns_it_about_the_tcp(remote: bool):
    """A 1 N lateral contact force on the peg's tip, read by a wrist sensor at the TCP (a 0.045 N m torque there):
    about the tip it is a pure force, so the offset only slides; about the TCP it also turns the part."""
    admittance = REMOTE_CENTRE if remote else dataclasses.replace(REMOTE_CENTRE, remote_centre=False)
    core, tcp = _core(admittance)
    tip = core.believed_object_pose(tcp).p
    force = torch.tensor([[1.0, 0.0, 0.0]])
    wrench_at_tcp = torch.cat([force, torch.linalg.cross(tip - tcp.p, force, dim=1)], dim=1)
    for _ in range(10):
        core.after_control_step(wrench_at_tcp, tcp)
    offset = core.admittance_state.offset[0]
    assert float(offset[0]) > 1e-4  # it slides along the push either way
    turn = float(torch.linalg.norm(offset[3:]))
    assert (turn < 1e-9) if remote else (turn > 1e-3), turn
    # and the tool target moves so that the tip, not the TCP, is where the offset says
    target = core.tool_target(torch.zeros((1, 6)), tcp)
    tip_target = (target * Pose.create(core.nominal_grasp)).p
    if remote:
        torch.testing.assert_close(tip_target - tip, offset[None, :3], atol=1e-6, rtol=0)
