"""``mani-assembly bench``: control steps/s of FMBPegInsert-v1, AssemblyStep-v1 and Assembly-v1 against ManiSkill's
PegInsertionSide-v1 (the assembly step: the drone's south propeller onto its arm, with the hub, the four arms and the
north propeller fixed; the whole assembly: the drone, two Pandas, nine parts and their fixtures, its insertions run by
the motion tracker so that every kind of operation is timed, picks, transits and insertions).

Both envs run in the same process, ``obs_mode="state"``, sparse reward, one CPU env each, with end-effector pose
control on both sides (ManiSkill: ``pd_ee_delta_pose``; ours: object delta poses turned into joint targets by our
pinocchio IK for the Panda, exact joint targets for the free gripper), random actions, reset on episode end.
Rounds are interleaved so that machine noise hits every env alike; we report medians and the ratio ours/theirs, of
wall-clock steps/s (``ratio*``) and of steps per CPU second of this process (``cpu_ratio*``: on a machine shared with
other jobs the wall clock also counts the time the process waited for a core, the CPU clock does not).
"""

from __future__ import annotations

import statistics
import time

import gymnasium as gym
import mani_skill.envs  # noqa: F401
import numpy as np

import mani_assembly.envs  # noqa: F401  (registers the tasks, as `import mani_skill.envs` does)

REFERENCE = "PegInsertionSide-v1 (panda, pd_ee_delta_pose)"
OURS_PANDA = "FMBPegInsert-v1 (panda)"
OURS_FLOATING = "FMBPegInsert-v1 (floating_panda_gripper)"
OURS_STEP = "AssemblyStep-v1 (drone step 5, floating_panda_gripper)"
OURS_ASSEMBLY = "Assembly-v1 (drone, two panda, motion tracking)"


def _make_envs() -> dict[str, gym.Env]:
    return {
        REFERENCE: gym.make(
            "PegInsertionSide-v1", obs_mode="state", reward_mode="sparse", control_mode="pd_ee_delta_pose"
        ),
        OURS_PANDA: gym.make(
            "FMBPegInsert-v1", peg="hexagon", robot_uids="panda", obs_mode="state", reward_mode="sparse"
        ),
        OURS_FLOATING: gym.make(
            "FMBPegInsert-v1",
            peg="hexagon",
            robot_uids="floating_panda_gripper",
            obs_mode="state",
            reward_mode="sparse",
        ),
        OURS_STEP: gym.make(
            "AssemblyStep-v1",
            assembly="drone",
            step=5,
            robot_uids="floating_panda_gripper",
            obs_mode="state",
            reward_mode="sparse",
        ),
        OURS_ASSEMBLY: gym.make("Assembly-v1", assembly="drone", obs_mode="state", reward_mode="sparse"),
    }


def _time_steps(env: gym.Env, steps: int, rng: np.random.Generator) -> tuple[float, float]:
    space = env.action_space
    base = env.unwrapped
    tracker = None
    if getattr(base, "inserting", None) is not None:  # Assembly-v1: the tracker inserts, the plan does the rest
        from mani_assembly.control.motion_tracking import MotionTracker
        from mani_assembly.evaluation.rollout import assembly_tracking

        tracker = MotionTracker(assembly_tracking())
    start, start_cpu = time.perf_counter(), time.process_time()
    for _ in range(steps):
        if tracker is not None:
            if base.insertion_started:
                tracker.reset()
            action = tracker(base) if base.inserting else np.zeros(6, dtype=np.float32)
        else:
            action = rng.uniform(space.low, space.high).astype(np.float32)
        _, _, terminated, truncated, _ = env.step(action)
        if bool(np.asarray(terminated).any()) or bool(np.asarray(truncated).any()):
            env.reset()
    return steps / (time.perf_counter() - start), steps / (time.process_time() - start_cpu)


def run_speed_benchmark(steps: int = 300, warmup: int = 30, rounds: int = 3, seed: int = 0) -> dict:
    """Interleaved timing of the envs; returns medians, every round, and the ratios (wall clock and CPU time)."""
    envs = _make_envs()
    rng = np.random.default_rng(seed)
    for env in envs.values():
        env.reset(seed=seed)
        _time_steps(env, warmup, rng)
    samples: dict[str, list[float]] = {name: [] for name in envs}
    cpu_samples: dict[str, list[float]] = {name: [] for name in envs}
    for _ in range(rounds):
        for name, env in envs.items():
            wall, cpu = _time_steps(env, steps, rng)
            samples[name].append(wall)
            cpu_samples[name].append(cpu)
    for env in envs.values():
        env.close()
    medians = {name: statistics.median(v) for name, v in samples.items()}
    cpu = {name: statistics.median(v) for name, v in cpu_samples.items()}
    ours = {"": OURS_PANDA, "_floating": OURS_FLOATING, "_assembly_step": OURS_STEP, "_assembly": OURS_ASSEMBLY}
    return {
        "benchmark": "control steps/s, single CPU env, obs_mode=state, sparse reward, random actions",
        "steps_per_round": steps,
        "rounds": rounds,
        "envs": {
            name: {
                "steps_per_s": medians[name],
                "rounds": samples[name],
                "steps_per_cpu_s": cpu[name],
                "cpu_rounds": cpu_samples[name],
            }
            for name in envs
        },
        "reference": REFERENCE,
        **{f"ratio{key}": medians[name] / medians[REFERENCE] for key, name in ours.items()},
        **{f"cpu_ratio{key}": cpu[name] / cpu[REFERENCE] for key, name in ours.items()},
    }
