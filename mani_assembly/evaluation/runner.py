"""The public runner: one task's episodes under the evaluation protocol, and many tasks as jobs of
:mod:`mani_assembly.distributed` (local worker processes or Ray tasks).

A task is one peg of ``FMBPegInsert-v1`` or one step of an assembly plan as ``AssemblyStep-v1`` (``<assembly>/<step>``).
One CPU env per task, no partial resets, every episode starting at the pre-insertion pose (``reset_mode="nominal"``),
episodes seeded ``seed_start .. seed_start+episodes-1`` and run to the time limit (terminations ignored), recording
``success_once`` (success at any step: the rate we rank by, with every episode's outcome) and ``success_at_end``.
ManiSkill's protocol also reconfigures at every reset: in our tasks a reconfiguration only re-draws the peg or the
step (everything else is drawn at each reset from the seed), and a task here is one peg or one step, so
``reconfiguration_freq=0`` gives the same draws at a third of the cost. (Not the same physics to the bit: PhysX keeps
solver state across resets, so an episode after others can end 0.005-0.1 mm from the same episode alone; see
leaderboard/README.md, "Known limit".) :mod:`mani_assembly.evaluation.evaluate` builds a suite's results on this;
the leaderboard's re-evaluation and the planner's task check call it directly.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from mani_assembly.distributed import map_jobs
from mani_assembly.evaluation.controllers import Controller
from mani_assembly.hashing import file_sha256
from mani_assembly.protocol import (
    ASSEMBLY_PRESET,
    DEFAULT_NOISE_MODE,
    FMB_PRESET,
    RESET_MODE,
    SEED_START,
    STEP_SUCCESS,
    env_pose_noise,
)

__all__ = ["evaluate_task", "job_file", "make_task_env", "run_tasks", "task_env"]


def task_env(
    task: str, preset: str | None = None, plan: str | Path | None = None, step_success: str = STEP_SUCCESS
) -> tuple[str, dict]:
    """The env id and keyword arguments of one task: a peg name or ``<assembly>/<step>``, with its ``preset``
    (default: the protocol's for pegs or for steps). With ``plan`` (a plan folder or plan.json: bring your own CAD)
    the step of ``<name>/<step>`` is that plan's, whatever the name; ``step_success`` is an assembly step's success
    (``1cm``, the protocol's, or ``seat``). A dataset's step, ``<release>/<id>/<step>`` (the ``generated`` suite), is
    the plan ``tasks/<release>/<id>``'s."""
    if "/" in task:
        assembly, _, step = task.rpartition("/")
        if plan is not None:
            where = {"plan": str(plan)}
        else:  # a plan in a dataset release is found by its name under tasks/, as a shipped one is
            where = {"plan": assembly} if "/" in assembly else {"assembly": assembly}
        kwargs = {**where, "step": int(step), "preset": preset or ASSEMBLY_PRESET}
        if step_success != STEP_SUCCESS:
            kwargs["success"] = step_success
        return "AssemblyStep-v1", kwargs
    return "FMBPegInsert-v1", {"peg": task, "preset": preset or FMB_PRESET}


def make_task_env(
    task: str,
    robot: str,
    noise: float,
    noise_mode: str = DEFAULT_NOISE_MODE,
    preset: str | None = None,
    plan: str | Path | None = None,
    step_success: str = STEP_SUCCESS,
    **options: Any,
) -> tuple[str, Any]:
    """The env id and the env of one task as the protocol runs it (:func:`task_env`; the nominal reset, the error
    of ``noise`` read as ``noise_mode``, no reconfiguration, no observations: the controllers read the env or their
    wrapper's). ``options``: more ``gym.make`` keywords (a render mode)."""
    import gymnasium as gym

    import mani_assembly.envs  # noqa: F401  (registers the tasks, as `import mani_skill.envs` does)

    env_id, task_kwargs = task_env(task, preset, plan, step_success)
    env = gym.make(
        env_id,
        **task_kwargs,
        robot_uids=robot,
        **env_pose_noise(noise),
        noise_mode=noise_mode,
        reset_mode=RESET_MODE,
        reconfiguration_freq=0,  # one peg or step per task: reconfiguring would rebuild the same scene
        obs_mode="none",
        **options,
    )
    return env_id, env


def evaluate_task(
    task: str,
    policy: str,
    episodes: int,
    robot: str,
    noise: float,
    max_steps: int | None,
    until_success: bool = False,
    preset: str = FMB_PRESET,
    noise_mode: str = DEFAULT_NOISE_MODE,
    seed_start: int = SEED_START,
    plan: str | Path | None = None,
    progress: bool = True,
    step_success: str = STEP_SUCCESS,
) -> dict:
    """Run ``episodes`` episodes of one task, seeds ``seed_start..``; returns counts, the outcome of every episode,
    where each ended (``ends``: depth, lateral offset and angle against the success thresholds) and the horizon
    (picklable, for worker processes). ``plan``: the plan folder of an ``<name>/<step>`` task (see :func:`task_env`).

    ``until_success`` ends an episode at its first success (``success_once`` is then known; ``success_at_end`` is
    not measured): the same rate we rank by, for a fraction of the CPU when most episodes succeed early.
    """
    import gymnasium as gym
    import torch
    from tqdm import tqdm

    torch.set_num_threads(1)  # one env per process: tiny tensors, extra threads would only spin against the others
    controller = Controller(policy)
    env_id, raw_env = make_task_env(task, robot, noise, noise_mode, preset, plan, step_success)
    env = controller.wrap(raw_env)
    limit = int(gym.spec(env_id).max_episode_steps)
    horizon = int(max_steps or limit)
    once = at_end = 0
    outcomes: list[int] = []
    ends: list[dict] = []
    start = time.perf_counter()
    seeds = range(seed_start, seed_start + episodes)
    bar = tqdm(seeds, desc=f"{policy.split(':')[0]} {task}", unit="episode", leave=False, disable=not progress)
    for seed in bar:
        hit, info = _run_episode(env, controller, seed, horizon, until_success)
        once += int(hit)
        outcomes.append(int(hit))
        at_end += int(bool(info["success"][0]))
        ends.append(_episode_end(env.unwrapped, info))
    env.close()
    return {
        "task": task,
        "once": once,
        "at_end": at_end,
        "episodes": episodes,
        "outcomes": outcomes,
        "ends": ends,
        "horizon": horizon,
        "env_horizon_limit": limit,
        "wall_s": time.perf_counter() - start,
    }


def _run_episode(env, controller: Controller, seed: int, horizon: int, until_success: bool) -> tuple[bool, dict]:
    """One episode of ``horizon`` control steps (to its first success with ``until_success``): whether it succeeded
    at some step, and the last step's ``info``."""
    obs, _ = env.reset(seed=seed)
    controller.reset(seed)
    hit = False
    for _ in range(horizon):
        obs, _, _, _, info = env.step(controller(env, obs))
        hit = hit or bool(info["success"][0])
        if hit and until_success:
            break
    return hit, info


def _episode_end(base, info: dict) -> dict:
    """Where an episode ended, in mm and deg, beside the success thresholds it was held to."""
    core = base.insertion
    return {
        "depth_mm": 1e3 * float(info["depth"][0]),
        "lateral_mm": 1e3 * float(info["lateral"][0]),
        "angle_deg": float(np.rad2deg(float(info["angle"][0]))),
        "need_depth_mm": 1e3 * float(core.success_depth[0]),
        "max_lateral_mm": 1e3 * float(core.success_lateral[0]),
        "max_angle_deg": float(np.rad2deg(float(core.success_angle[0]))),
    }


def run_tasks(
    args: list[tuple],
    workers: int,
    step_success: str = STEP_SUCCESS,
    *,
    backend: str = "local",
    address: str | None = None,
    resume: str | Path | None = None,
) -> list[dict]:
    """:func:`evaluate_task` on each argument tuple, one job each (:func:`mani_assembly.distributed.map_jobs`: local
    worker processes or Ray tasks), the rows in the order of ``args``. With ``resume`` (a folder) each row is
    written there as it finishes, under a name that hashes every argument of its task (and the checkpoint's bytes),
    so a rerun of the same sweep skips the tasks already written and a changed sweep runs afresh."""
    jobs = [_task_job(a, step_success) for a in args]
    paths = None if resume is None else [Path(resume) / job_file(job["task"], job, job["policy"]) for job in jobs]
    return map_jobs(
        _evaluate_job, jobs, backend=backend, address=address, workers=workers, result_paths=paths, desc="tasks"
    )


def _task_job(args: tuple, step_success: str) -> dict:
    """One task's :func:`evaluate_task` arguments by name (its positional ones, then ``step_success``)."""
    bound = _TASK_SIGNATURE.bind(*args, step_success=step_success)
    bound.apply_defaults()
    return {k: str(v) if isinstance(v, Path) else v for k, v in bound.arguments.items()}


_TASK_SIGNATURE = inspect.signature(evaluate_task)


def _evaluate_job(job: dict) -> dict:
    return evaluate_task(**job)


def job_file(name: str, job: dict, policy: str) -> str:
    """``<name>-<hash>.json``, the file a resumable sweep keeps one job's result in: the hash covers every argument
    of the job but its progress bar, and the bytes of ``policy``'s checkpoint (a file may change under its name)."""
    key = {k: v for k, v in job.items() if k != "progress"}
    path = policy.partition(":")[2]
    if path and Path(path).is_file():
        key["checkpoint_sha256"] = file_sha256(path)
    digest = hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:16]
    return f"{name.replace('/', '_')}-{digest}.json"
