"""The envs PPO trains on, as gymnasium's vector envs want them: one ManiSkill task as a plain numpy env with the
curriculum's reset bound (:class:`NumpyEnv`), every step of several assemblies as one env (:class:`AssemblyStepMix`),
the insertions of whole assembly rollouts as episodes (:class:`AssemblyRollouts`), and the env-only throughput that
training's is compared with (:func:`measure_env_sps`). ``baselines/ppo.py`` builds them (its ``make_env``); nothing
here knows the algorithm."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import torch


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


def draw_weights(outcomes: list[list[bool]], sampling: str, floor: float) -> np.ndarray:
    """The probability of drawing each of several choices (steps, assemblies) from their recent outcomes: equal
    (``sampling="uniform"``), or (``"failures"``) in proportion to each one's failure rate (at least ``floor``; 1 for
    one not yet tried), so that what fails gets the practice."""
    if sampling == "uniform":
        return np.full(len(outcomes), 1.0 / len(outcomes))
    fail = [1.0 - float(np.mean(o)) if o else 1.0 for o in outcomes]
    w = np.maximum(np.asarray(fail), floor)
    return w / w.sum()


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
        return draw_weights([self.outcomes[s] for s in self.steps], self.sampling, self.floor)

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


class AssemblyRollouts(gym.Env):
    """The insertions of whole ``Assembly-v1`` rollouts as episodes (in one worker process): fine-tuning in the test
    scenario itself, the paper's "little amount of data from the test scenario".

    An episode is one insertion of a running rollout. The script between insertions (motions, grasps, welds,
    regrasps) runs inside ``reset``, its actions ignored as the env ignores them there. A seated insertion ends its
    episode with reward 1 and the rollout goes on, so the next episode starts from the sub-assembly as the policy's own
    seats left it: the parts welded where they stood, the holding arm giving under the load. ``AssemblyStep-v1``, with
    the other parts at their planned poses on a fixed base, has neither. An insertion still short of its seat at the
    horizon ends the rollout (the episode is truncated, a time limit, not terminated), and so does any other failure;
    the next reset starts a new rollout. Its assembly is drawn uniformly, or (``sampling="failures"``) in proportion to
    the assembly's whole-rollout failures over its last ``window`` rollouts here (at least ``floor``; 1 before its
    first). Its seed is drawn at or above :data:`ROLLOUT_SEED_BASE`, apart from the evaluation's seeds. Each
    assembly's env is built on first use and kept. Observations, rewards and ``info["success"]`` come as the
    ManiSkill envs give them (batch of one), for :class:`NumpyEnv`."""

    def __init__(self, make_rollout, assemblies: tuple[str, ...], sampling: str = "uniform", window: int = 20):
        self.make_rollout, self.assemblies, self.sampling = make_rollout, tuple(assemblies), sampling
        self.window, self.floor = window, 0.1
        self.envs: dict = {}
        self.outcomes: dict[str, list[bool]] = {name: [] for name in self.assemblies}
        first = self._env(self.assemblies[0])
        self.single_observation_space = self.observation_space = first.single_observation_space
        self.single_action_space = self.action_space = first.single_action_space
        self.rng, self.current, self.step_index = np.random.default_rng(0), None, -1

    def _env(self, assembly: str) -> gym.Env:
        if assembly not in self.envs:
            self.envs[assembly] = self.make_rollout(assembly)
        return self.envs[assembly]

    def weights(self) -> np.ndarray:
        """The draw's probability of each assembly."""
        return draw_weights([self.outcomes[a] for a in self.assemblies], self.sampling, self.floor)

    def _end_rollout(self) -> None:
        if self.current is not None:
            base = self._env(self.current).unwrapped
            self.outcomes[self.current] = (self.outcomes[self.current] + [base.whole_success])[-self.window :]
        self.current = None

    def _start_rollout(self) -> None:
        self.current = self.assemblies[int(self.rng.choice(len(self.assemblies), p=self.weights()))]
        self._env(self.current).reset(seed=ROLLOUT_SEED_BASE + int(self.rng.integers(2**30)))

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
            self._end_rollout()
        if self.current is not None and self._env(self.current).unwrapped.inserting:
            self._end_rollout()  # an episode cut short by the trainer's own horizon: this rollout cannot go on
        while True:
            if self.current is None:
                self._start_rollout()
            env = self._env(self.current)
            base = env.unwrapped
            while not base.inserting:  # the script up to the next insertion, or to the rollout's end
                _, _, terminated, truncated, _ = env.step(torch.zeros((1, 6)))
                if bool(terminated[0]) or bool(truncated[0]):
                    break
            if base.inserting:
                env._on_reset()  # the insertion frame of this insertion, as the rollout's controller gets it
                self.step_index = int(base.current_step)
                return env.observation(), {}
            self._end_rollout()

    def step(self, action):
        env = self._env(self.current)
        base = env.unwrapped
        obs, _, terminated, truncated, info = env.step(torch.as_tensor(action, dtype=torch.float32).reshape(1, 6))
        seated = base.step_results[self.step_index]["success"] is True
        ended = not base.inserting or bool(terminated[0]) or bool(truncated[0])
        if ended and not seated:
            self._end_rollout()
        info = {**info, "success": torch.tensor([seated])}
        return obs, torch.tensor([float(seated)]), torch.tensor([seated]), torch.tensor([ended and not seated]), info

    def close(self):
        for env in self.envs.values():
            env.close()


ROLLOUT_SEED_BASE = 1_000_000
"""The training rollouts' seeds start here, apart from the evaluation's (``rollout --seed 0``: 0-19)."""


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
