"""Can a sparse reward be found at all? Success of simple policies from guided starts (docs/physics.md).

    python -m mani_assembly.bench.exploration                         # the table of docs/physics.md
    python -m mani_assembly.bench.exploration --policies random --log-std -1.5 --episodes 10
    python -m mani_assembly.bench.exploration --start nominal --pre-range 10 20      # 1-2 cm before the entry
    python -m mani_assembly.bench.exploration --start nominal --pre-range 1 100 --pre-sampling log_uniform \
        --horizon 100 --log-std -2 --noise-modes in_hand --episodes 120               # ppo.py's training start

PPO learns from the sparse success reward only once its untrained policy succeeds now and then. This measures how
often that happens from the path-guided starts at the curriculum's first level (``guided_lower_bound=0``), and how
much the exploration noise costs a policy that already pushes the right way. Policies, in the equivariant action
space (``EquivariantWrapper``, 1 cm / 0.1 rad per unit):

- ``random``: the untrained PPO policy, a zero-mean Gaussian of standard deviation ``exp(log_std)`` (``ppo.py``'s
  ``--init-log-std``, default -1), clipped to [-1, 1];
- ``push``: 5 mm per control step along the insertion axis and nothing else;
- ``push+random``: both.

``--start nominal`` measures the non-guided start instead (Global and Equiv): the part on its planned path,
``--pre-range`` millimetres before the joint's entry (the env's ``pre_insertion_range``).

Floating Panda gripper, ``paper`` board, every peg drawn by the seed (``peg="all"``, reconfigured at every reset),
seeds ``1000..1000+episodes-1``, ``--horizon`` control steps (default 60). Prints one JSON line per policy.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch

import mani_assembly.envs  # noqa: F401  (registers the tasks)
from mani_assembly.envs.insertion.sampling import PRE_INSERTION_SAMPLINGS
from mani_assembly.wrappers import EquivariantWrapper

POLICIES = ("random", "push", "push+random")
PUSH = 0.5  # action units along the frame's -z (the insertion direction): 5 mm per control step


def policy_action(policy: str, rng: np.random.Generator, log_std: float) -> np.ndarray:
    """One equivariant action ``(1, 6)`` of ``policy``."""
    if policy not in POLICIES:
        raise ValueError(f"policy {policy!r} is not one of: {', '.join(POLICIES)}")
    action = np.zeros(6)
    if "push" in policy:
        action[2] = -PUSH
    if "random" in policy:
        action += rng.normal(0.0, float(np.exp(log_std)), 6)
    return np.clip(action, -1.0, 1.0).astype(np.float32)[None]


def start_successes(
    policy: str,
    episodes: int,
    noise_mode: str,
    log_std: float = -1.0,
    horizon: int = 60,
    lower_bound: float = 0.0,
    start: str = "guided",
    pre_range_m: tuple[float, float] | None = None,
    pre_sampling: str = "uniform",
) -> tuple[int, int]:
    """(successes, episodes) of ``policy`` from ``start`` (``guided``, at curriculum level ``lower_bound``, or
    ``nominal``) with the env's pre-insertion range ``pre_range_m`` (None: its default), drawn by ``pre_sampling``."""
    extra = {"pre_insertion_sampling": pre_sampling}
    if pre_range_m is not None:
        extra["pre_insertion_range"] = tuple(pre_range_m)
    env = EquivariantWrapper(
        gym.make(
            "FMBPegInsert-v1",
            robot_uids="floating_panda_gripper",
            reset_mode=start,
            **extra,
            reward_mode="sparse",
            preset="paper",
            noise_mode=noise_mode,
            obs_mode="none",
            reconfiguration_freq=1,
        )
    )
    rng, wins = np.random.default_rng(0), 0
    for episode in range(episodes):
        env.reset(seed=1000 + episode, options={"guided_lower_bound": lower_bound} if start == "guided" else None)
        for _ in range(horizon):
            _, _, _, _, info = env.step(policy_action(policy, rng, log_std))
            if bool(info["success"][0]):
                wins += 1
                break
    env.close()
    return wins, episodes


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policies", nargs="+", default=list(POLICIES), choices=POLICIES)
    parser.add_argument("--noise-modes", nargs="+", default=["observation", "in_hand"])
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--log-std", type=float, default=-1.0, help="log standard deviation of the random part")
    parser.add_argument("--lower-bound", type=float, default=0.0, help="the curriculum level of the starts")
    parser.add_argument("--start", choices=("guided", "nominal"), default="guided")
    parser.add_argument("--pre-range", type=float, nargs=2, default=None, help="mm before the entry (nominal)")
    parser.add_argument("--pre-sampling", choices=PRE_INSERTION_SAMPLINGS, default="uniform")
    parser.add_argument("--horizon", type=int, default=60, help="control steps per episode")
    args = parser.parse_args(argv)
    pre = None if args.pre_range is None else (args.pre_range[0] * 1e-3, args.pre_range[1] * 1e-3)
    torch.set_num_threads(1)
    for noise_mode in args.noise_modes:
        for policy in args.policies:
            start = time.process_time()
            wins, n = start_successes(
                policy,
                args.episodes,
                noise_mode,
                args.log_std,
                args.horizon,
                args.lower_bound,
                args.start,
                pre,
                args.pre_sampling,
            )
            row = dict(policy=policy, noise_mode=noise_mode, log_std=args.log_std, start=args.start)
            if args.start == "guided":
                row.update(lower_bound=args.lower_bound)
            else:
                row.update(pre_range_mm=args.pre_range, pre_sampling=args.pre_sampling)
            row.update(horizon=args.horizon)
            row.update(successes=wins, episodes=n, cpu_s=round(time.process_time() - start, 1))
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
