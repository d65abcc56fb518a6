"""The envs PPO trains on, as gymnasium's vector envs want them: one ManiSkill task as a plain numpy env with the
curriculum's reset bound (:class:`NumpyEnv`), every step of several assemblies as one env (:class:`AssemblyStepMix`),
and the env-only throughput that training's is compared with (:func:`measure_env_sps`). ``baselines/ppo.py`` builds
them (its ``make_env``); nothing here knows the algorithm."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np


class NumpyEnv(gym.Wrapper):
    """One single-env ManiSkill task as a plain numpy env for gymnasium's vector envs (runs in a worker process).

    Holds the curriculum's reset lower bound (``set_lower_bound`` through ``VectorEnv.call``) and passes it at every
    reset, auto-resets included.
    """

    def __init__(self, env: gym.Env, guided: bool, max_episode_steps: int):
        super().__init__(env)
        self.observation_space = env.single_observation_space
        self.action_space = env.single_action_space
        self.guided, self.lower_bound, self.max_episode_steps, self.t = guided, 0.0, max_episode_steps, 0

    def set_lower_bound(self, value: float) -> None:
        self.lower_bound = float(value)

    def reset(self, *, seed=None, options=None):
        options = dict(options or {})
        if self.guided:
            options.setdefault("guided_lower_bound", self.lower_bound)
        obs, _ = self.env.reset(seed=seed, options=options)
        self.t = 0
        return obs[0].cpu().numpy(), {}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        success = bool(info["success"][0])
        truncated = bool(truncated[0]) or self.t >= self.max_episode_steps
        return obs[0].cpu().numpy(), float(reward[0]), bool(terminated[0]), truncated, {"success": success}


class AssemblyStepMix(gym.Env):
    """Every step of several assemblies as one env (in one worker process): each episode runs a step drawn uniformly,
    or (``sampling="failures"``) in proportion to how often the step failed over its last ``window`` episodes here
    (at least ``floor``; 1 before its first), so the steps that fail get the practice. Seeded from the first seeded
    reset. Each step's ``AssemblyStep-v1`` is built on first use and kept (one scene per step, never reconfigured:
    about 0.3 s and 2 MB each)."""

    def __init__(self, make_step, steps: list[tuple[str, int]], sampling: str = "uniform", window: int = 20):
        self.make_step, self.steps, self.sampling, self.window, self.floor = make_step, steps, sampling, window, 0.1
        self.envs: dict = {}
        self.outcomes: dict[tuple[str, int], list[bool]] = {step: [] for step in steps}
        first = self._env(steps[0])
        self.single_observation_space = self.observation_space = first.single_observation_space
        self.single_action_space = self.action_space = first.single_action_space
        self.rng, self.current, self.ran, self.succeeded = np.random.default_rng(0), steps[0], False, False

    def _env(self, step: tuple[str, int]) -> gym.Env:
        if step not in self.envs:
            self.envs[step] = self.make_step(*step)
        return self.envs[step]

    def weights(self) -> np.ndarray:
        """The draw's probability of each step."""
        if self.sampling == "uniform":
            return np.full(len(self.steps), 1.0 / len(self.steps))
        fail = [1.0 - float(np.mean(o)) if o else 1.0 for o in (self.outcomes[s] for s in self.steps)]
        w = np.maximum(np.asarray(fail), self.floor)
        return w / w.sum()

    def reset(self, *, seed=None, options=None):
        if self.ran:  # the episode that ends here: its outcome, for the failure-weighted draw
            self.outcomes[self.current] = (self.outcomes[self.current] + [self.succeeded])[-self.window :]
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.current = self.steps[int(self.rng.choice(len(self.steps), p=self.weights()))]
        self.ran, self.succeeded = False, False
        return self._env(self.current).reset(seed=int(self.rng.integers(2**31)), options=options)

    def step(self, action):
        out = self._env(self.current).step(action)
        self.ran, self.succeeded = True, self.succeeded or bool(out[-1]["success"][0])
        return out

    def close(self):
        for env in self.envs.values():
            env.close()


def assembly_steps(assemblies: tuple[str, ...]) -> list[tuple[str, int]]:
    """Every (assembly, step index) of the shipped ``assemblies``, in plan order."""
    from mani_assembly.plans.steps import resolve_step_plan

    return [(name, k) for name in assemblies for k in range(len(resolve_step_plan(name, None).steps))]


def measure_env_sps(envs: gym.vector.VectorEnv, steps: int, seed: int, log_std: float) -> float:
    """Env-only steps/s of ``envs`` (all envs counted) under random actions, after a reset with ``seed`` (the pegs)
    and a few untimed steps.

    The actions are drawn as the untrained policy draws them (zero-mean Gaussian of standard deviation
    ``exp(log_std)``, clipped to [-1, 1]): the physics cost of a step depends on how far the part moves and how hard
    it hits the board, so uniform actions over the whole box would time a different, slower env."""
    rng = np.random.default_rng(seed)
    shape, std = envs.action_space.shape, float(np.exp(log_std))

    def random_action() -> np.ndarray:
        return np.clip(rng.normal(0.0, std, shape), -1.0, 1.0).astype(np.float32)

    envs.reset(seed=seed)
    for _ in range(min(16, max(1, steps // 8))):  # warm-up: first contacts, lazy allocations
        envs.step(random_action())
    start = time.perf_counter()
    for _ in range(steps):
        envs.step(random_action())
    return steps * envs.num_envs / (time.perf_counter() - start)
