"""The benchmark protocol holds: the env defaults are the protocol, a blind push fails it, the readings put the error
where they say, and every controller acts on observable quantities only."""

from __future__ import annotations

from contextlib import contextmanager

import gymnasium as gym
import pytest
import torch

import mani_assembly.envs  # noqa: F401  (registers the tasks)
from mani_assembly import protocol
from mani_assembly.evaluation.controllers import Controller
from mani_assembly.evaluation.evaluate import evaluate
from mani_assembly.protocol import BLIND_PUSH_CEILING, DEFAULT_NOISE_MODE, suites

SHIPPED = "baselines/checkpoints/equiv_guided.pt"
FLOOR_SEEDS = 7000  # seeds 7000.. : away from the 0..99 the tables are measured on


# ------------------------------------------------------------------------------------------------- the floors
def test_blind_push_fails_the_default_protocol_on_the_pegs():
    """A controller that reads nothing and pushes 1 cm a step along the axis must not pass the benchmark."""
    doc = evaluate(
        "blind_push", "fmb", 5, "floating_panda_gripper", workers=2, until_success=True, seed_start=FLOOR_SEEDS
    )
    assert doc["protocol"]["noise_mode"] == DEFAULT_NOISE_MODE and doc["protocol"]["preset"] == "paper"
    assert doc["mean_success"] <= BLIND_PUSH_CEILING["fmb"], doc["mean_success"]


def test_blind_push_fails_the_default_protocol_on_the_first_assembly_steps():
    first_steps = [suites()[name][0] for name in protocol.ASSEMBLY_NAMES]
    doc = evaluate(
        "blind_push",
        "assemblies",
        5,
        tasks=first_steps,
        workers=2,
        until_success=True,
        preset="paper",  # the bevelled joints: the easier geometry for a push
        seed_start=FLOOR_SEEDS,
    )
    assert doc["mean_success"] <= BLIND_PUSH_CEILING["first_steps"], doc["mean_success"]


def test_the_observation_reading_is_passed_by_a_blind_push():
    """Why ``observation`` is never ranked: with an exact grasp the part starts on its path, so pushing blindly
    inserts (0.975 over 40 episodes on the 8 pegs)."""
    doc = evaluate(
        "blind_push",
        "fmb",
        3,
        "floating_panda_gripper",
        workers=1,
        tasks=["round", "hexagon", "three_prong"],
        until_success=True,
        noise_mode="observation",
        seed_start=FLOOR_SEEDS,
    )
    assert doc["mean_success"] >= 0.8
    assert not protocol.is_ranked("observation") and protocol.is_ranked("in_hand") and protocol.is_ranked("hidden")


# ------------------------------------------------------------------------------------------------- defaults
@pytest.mark.parametrize(
    "env_id, kwargs, preset",
    [
        ("FMBPegInsert-v1", {"peg": "round"}, protocol.FMB_PRESET),
        ("AssemblyStep-v1", {"assembly": "beams", "step": 0}, protocol.ASSEMBLY_PRESET),
    ],
)
def test_env_defaults_are_the_protocol(env_id, kwargs, preset):
    env = gym.make(env_id, robot_uids="floating_panda_gripper", **kwargs)
    base = env.unwrapped
    assert (base.preset, base.noise_mode, base.reset_mode) == (preset, DEFAULT_NOISE_MODE, protocol.RESET_MODE)
    assert gym.spec(env_id).max_episode_steps == protocol.ENV_HORIZON_LIMITS[env_id]
    env.close()


def test_unknown_policy_and_noise_mode_are_refused_with_the_choices():
    with pytest.raises(ValueError, match="policy 'push' is not one of: motion_tracking, blind_push, random"):
        protocol.check_policy("push")
    with pytest.raises(ValueError, match="noise_mode 'both' is not one of: in_hand, hidden, observation"):
        protocol.check_noise_mode("both")


# ------------------------------------------------------------------------------------------------- readings
@pytest.mark.parametrize("noise_mode", ["in_hand", "hidden", "observation"])
def test_each_reading_puts_the_error_where_it_says(noise_mode):
    env = gym.make("FMBPegInsert-v1", peg="hexagon", robot_uids="floating_panda_gripper", noise_mode=noise_mode)
    env.reset(seed=3)
    base = env.unwrapped
    true_pose = base.held_part.pose.raw_pose
    believed = base.believed_object_pose().raw_pose
    observed = base.observed_held_pose()
    error = torch.linalg.norm(true_pose[:, :3] - believed[:, :3]).item()
    assert 1e-4 < error <= 0.0041  # the error is drawn up to 4 mm (its rotation moves the frame a little more)
    if noise_mode in ("observation", "hidden"):  # the policy sees only the belief (exact grasp / physical error)
        torch.testing.assert_close(observed, believed)
    else:  # the grasp is off, and the policy sees the part as it is
        torch.testing.assert_close(observed, true_pose)
    env.close()


def test_hidden_and_in_hand_draw_the_same_physical_episode():
    """The two ranked readings differ only in what is observed: same grasp error, same start, same true pose."""
    poses = {}
    for mode in ("in_hand", "hidden"):
        env = gym.make("FMBPegInsert-v1", peg="arch", robot_uids="floating_panda_gripper", noise_mode=mode)
        env.reset(seed=11)
        poses[mode] = (env.unwrapped.held_part.pose.raw_pose.clone(), env.unwrapped.true_grasp.clone())
        env.close()
    torch.testing.assert_close(poses["in_hand"][0], poses["hidden"][0])
    torch.testing.assert_close(poses["in_hand"][1], poses["hidden"][1])


# ------------------------------------------------------------------------------------------------- observables
class _Privileged:
    def __init__(self, name: str):
        self.name = name

    def __getattr__(self, attr):
        raise AssertionError(f"a controller read the privileged {self.name}.{attr}")


class _CoreWithoutTruth:
    """The insertion core with its true-pose quantities raising: the truth stays the env's, for ``info``."""

    PRIVILEGED = ("true_grasp", "evaluate", "depth_and_lateral", "orientation_error", "shaping_potential")

    def __init__(self, core):
        object.__setattr__(self, "_core", core)

    def __getattr__(self, attr):
        if attr in self.PRIVILEGED:
            raise AssertionError(f"a controller read the privileged insertion.{attr}")
        return getattr(self._core, attr)

    def __setattr__(self, attr, value):
        setattr(self._core, attr, value)


@contextmanager
def privileged_raising(base):
    """While a controller acts: the held part's true pose, ``evaluate`` and the core's truth raise."""
    held, core = base.held_part, base.insertion
    base.held_part, base.insertion = _Privileged("held_part"), _CoreWithoutTruth(core)
    base.evaluate = lambda: (_ for _ in ()).throw(AssertionError("a controller called the privileged evaluate()"))
    try:
        yield
    finally:
        base.held_part, base.insertion = held, core
        del base.evaluate


def test_the_privileged_guard_raises():
    env = gym.make("FMBPegInsert-v1", peg="round", robot_uids="floating_panda_gripper")
    env.reset(seed=0)
    base = env.unwrapped
    with privileged_raising(base):
        with pytest.raises(AssertionError, match="privileged evaluate"):
            base.evaluate()
        with pytest.raises(AssertionError, match="privileged held_part.pose"):
            _ = base.held_part.pose
        with pytest.raises(AssertionError, match="privileged insertion.true_grasp"):
            _ = base.true_grasp
        base.believed_object_pose()  # the belief is the controller's
    assert bool(base.evaluate()["depth"].isfinite().all())  # and the truth is the env's again
    env.close()


@pytest.mark.parametrize("policy", ["motion_tracking", "blind_push", "random", f"ppo:{SHIPPED}", f"hybrid:{SHIPPED}"])
@pytest.mark.parametrize(
    "env_id, kwargs, noise_mode",
    [
        ("FMBPegInsert-v1", {"peg": "round"}, "in_hand"),
        ("AssemblyStep-v1", {"assembly": "beams", "step": 0}, "hidden"),
    ],
)
def test_every_controller_acts_on_observables_only(policy, env_id, kwargs, noise_mode):
    controller = Controller(policy)
    env = controller.wrap(gym.make(env_id, robot_uids="floating_panda_gripper", noise_mode=noise_mode, **kwargs))
    obs, _ = env.reset(seed=2)
    controller.reset(2)
    base = env.unwrapped
    for _ in range(40):
        with privileged_raising(base):
            action = controller(env, obs)
        obs, *_ = env.step(action)
    env.close()


def test_blind_push_commands_one_centimetre_along_the_axis_and_random_repeats_per_seed():
    from mani_assembly.control.scripted import BlindPush, RandomActions

    env = gym.make("FMBPegInsert-v1", peg="oval", robot_uids="floating_panda_gripper")
    env.reset(seed=5, options={"board_pose": [0.5, 0.1, 0.3, 0.7071068, 0.7071068, 0, 0]})  # a side insertion
    action = BlindPush()(env)
    torch.testing.assert_close(action[:, :3], env.unwrapped.insertion_axis / (env.unwrapped.action_pos_scale / 0.01))
    assert torch.count_nonzero(action[:, 3:]) == 0
    random = RandomActions()
    random.reset(4)
    first = torch.stack([random(env) for _ in range(3)])
    random.reset(4)
    torch.testing.assert_close(first, torch.stack([random(env) for _ in range(3)]))
    assert float(first.abs().max()) <= 1.0 and float(first.std()) > 0.3
    env.close()
