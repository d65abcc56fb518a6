"""``mani-assembly bench --ppo``: training steps/s of ``baselines/ppo.py`` against env-only steps/s of its vector env.

A short PPO run (by default 2 updates of 2 envs x 256 steps, the training's rollout, in a temporary runs folder) with
``--measure-env-sps-steps``: before training, the same ``AsyncVectorEnv`` (one process per env) is stepped with
random actions drawn as the untrained policy draws them; the ratio PPO / env-only is the share of the env's speed
that training keeps (rollout inference, buffers and the PPO update are the rest). ``baselines/ppo.py`` is part of the
source checkout, not of the installed package.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

PPO_SCRIPT = Path(__file__).resolve().parents[2] / "baselines" / "ppo.py"


def run_ppo_throughput(
    num_envs: int = 2,
    num_steps: int = 256,
    updates: int = 2,
    env_steps: int = 256,
    variant: str = "equiv_guided",
    timeout_s: float = 900.0,
) -> dict:
    """Run the short PPO and return its ``throughput.json`` (``env_sps``, ``ppo_sps``, ``sps_ratio``, timings)."""
    if not PPO_SCRIPT.exists():
        raise FileNotFoundError(f"{PPO_SCRIPT} not found: the PPO benchmark needs the source checkout")
    with tempfile.TemporaryDirectory(prefix="ppo_bench_") as runs:
        cmd = [
            sys.executable,
            str(PPO_SCRIPT),
            "--variant",
            variant,
            "--num-envs",
            str(num_envs),
            "--num-steps",
            str(num_steps),
            "--total-timesteps",
            str(updates * num_envs * num_steps),
            "--measure-env-sps-steps",
            str(env_steps),
            "--checkpoint-every",
            str(updates),
            "--runs-dir",
            runs,
            "--run-name",
            "bench",
        ]
        done = subprocess.run(cmd, cwd=PPO_SCRIPT.parents[1], capture_output=True, text=True, timeout=timeout_s)
        if done.returncode != 0:
            raise RuntimeError(f"baselines/ppo.py failed ({done.returncode}):\n{done.stderr[-3000:]}")
        result = json.loads((Path(runs) / "bench" / "throughput.json").read_text())
    result["benchmark"] = (
        f"PPO ({variant}) training steps/s vs env-only steps/s, {num_envs} envs (one process each) x {num_steps} "
        f"steps x {updates} updates; env-only: {env_steps} vector steps of random actions"
    )
    return result


def format_result(result: dict) -> str:
    return (
        f"env-only {result['env_sps']:.1f} steps/s, PPO {result['ppo_sps']:.1f} steps/s, "
        f"ratio PPO/env-only = {result['sps_ratio']:.2f} (env.step {result['env_step_s']:.1f} s, "
        f"update {result['update_s']:.1f} s, learner rest {result['learner_rollout_s']:.1f} s)"
    )
