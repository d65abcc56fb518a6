"""baselines/ppo.py end to end: a tiny training run with its throughput measured, weights-only checkpoints, and
kill-then-resume marked on the curve."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from mani_assembly.policies import load_policy

REPO = Path(__file__).resolve().parents[1]
PPO = REPO / "baselines" / "ppo.py"
TINY = ["--num-envs", "2", "--num-steps", "32", "--num-minibatches", "2", "--update-epochs", "2"]


def _scalars(run_dir: Path, tag: str) -> list[tuple[int, float]]:
    """(step, value) of one TensorBoard scalar over every event file of a run (a resumed run has several)."""
    out = []
    for path in sorted(run_dir.glob("events.out.tfevents.*")):
        events = EventAccumulator(str(path))
        events.Reload()
        if tag in events.Tags()["scalars"]:
            out += [(e.step, e.value) for e in events.Scalars(tag)]
    return out


def test_tiny_training_run_writes_a_weights_only_checkpoint(tmp_path):
    cmd = [sys.executable, str(PPO), "--variant", "equiv_guided", "--total-timesteps", "128", "--checkpoint-every", "1"]
    cmd += ["--measure-env-sps-steps", "8", "--no-policy-step-needs-reward", "--value-warmup-updates", "1"]
    done = subprocess.run(
        cmd + TINY + ["--runs-dir", str(tmp_path), "--run-name", "smoke"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    path = tmp_path / "smoke" / "checkpoints" / "last.pt"
    checkpoint = torch.load(path, map_location="cpu", weights_only=True)  # no code is unpickled
    assert checkpoint["global_step"] == 128 and checkpoint["update"] == 2
    model, config = load_policy(path)
    assert config["variant"] == "equiv_guided" and config["obs_dim"] == 15
    # the benchmark's protocol by default, recorded where export and evaluation read it
    assert (config["reward_mode"], config["preset"], config["noise_mode"]) == ("sparse", "paper", "in_hand")
    # the training start, recorded: 1-100 mm before the entry, log-uniform (baselines/README.md)
    assert list(config["pre_insertion_mm"]) == [1.0, 100.0] and config["pre_insertion_sampling"] == "log_uniform"
    assert checkpoint["resumed_at"] == []
    # with the policy step on reward-free rollouts (the old rule), normalized value noise moves the policy anyway
    assert config["policy_step_needs_reward"] is False and config["value_warmup_updates"] == 1
    assert config["init_log_std"] == -2.0
    assert not torch.equal(checkpoint["model"]["actor_logstd"], torch.full((1, 6), -2.0))
    # the first update trains the value net alone (--value-warmup-updates 1), the second the policy too
    assert [v for _, v in _scalars(tmp_path / "smoke", "losses/policy_step")] == [0.0, 1.0]
    # throughput: env-only steps/s of the same vector env, training steps/s, their ratio, logged and written
    throughput = json.loads((tmp_path / "smoke" / "throughput.json").read_text())
    assert throughput["env_sps"] > 0 and throughput["ppo_sps"] > 0 and throughput["steps_timed"] == 128
    assert throughput["sps_ratio"] == throughput["ppo_sps"] / throughput["env_sps"]
    assert "ratio" in done.stdout and [s for s, _ in _scalars(tmp_path / "smoke", "charts/sps_ratio")] == [64, 128]
    assert model.act(torch.zeros(1, 15)).shape == (1, 6)
    assert any((tmp_path / "smoke").glob("events.out.tfevents.*"))  # TensorBoard log
    # shipping: weights and config only, loadable the same way, acting the same
    sys.path.insert(0, str(REPO / "baselines"))
    from export_policy import export_policy

    shipped = tmp_path / "shipped" / "equiv_guided.pt"
    export_policy(path, shipped)
    assert "optimizer" not in torch.load(shipped, weights_only=True) and shipped.with_suffix(".json").exists()
    model2, config2 = load_policy(shipped)
    obs = torch.randn(4, 15)
    assert torch.equal(model2.act(obs), model.act(obs)) and config2["global_step"] == 128
    assert config2["resumed_at"] == [] and config2["runs_dir"] == tmp_path.name  # no path of this machine


def test_killed_run_resumes_from_its_last_checkpoint(tmp_path):
    cmd = [sys.executable, str(PPO), "--variant", "equiv", "--total-timesteps", "640", "--checkpoint-every", "1"]
    cmd += ["--pre-insertion-mm", "50", "100", "--pre-insertion-sampling", "uniform"]  # the evaluation's start
    cmd += TINY + ["--runs-dir", str(tmp_path), "--run-name", "killed"]
    ckpt = tmp_path / "killed" / "checkpoints" / "last.pt"
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 240
    while time.time() < deadline and not ckpt.exists():  # checkpoints are written atomically: one that exists is whole
        time.sleep(0.02)  # kill at once: on a quiet machine the 10 tiny updates take about a second in all
    import os

    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert ckpt.exists(), "the run wrote no checkpoint before it was killed"
    killed_at = torch.load(ckpt, weights_only=True)["update"]
    assert killed_at < 10
    done = subprocess.run(cmd + ["--resume"], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    final = torch.load(ckpt, weights_only=True)
    assert final["update"] == 10 and final["global_step"] == 640
    # the curve shows where it resumed: in the checkpoint and as a scalar at that step
    assert final["resumed_at"] == [killed_at * 64]
    assert _scalars(tmp_path / "killed", "charts/resumed_at") == [(killed_at * 64, 1.0)]
    # from the evaluation's start the untrained policy never succeeds: no reward, so no policy step, ever (the
    # default); the critic still learns
    assert {v for _, v in _scalars(tmp_path / "killed", "losses/policy_step")} == {0.0}
    assert torch.equal(final["model"]["actor_logstd"], torch.full((1, 6), -2.0))
    assert _scalars(tmp_path / "killed", "losses/value_loss")


def test_bench_ppo_prints_the_ratio(monkeypatch, capsys):
    from mani_assembly import cli
    from mani_assembly.bench import ppo_throughput

    calls = []

    def fake(**kwargs):
        calls.append(kwargs)
        return {"env_sps": 80.0, "ppo_sps": 68.0, "sps_ratio": 0.85, "env_step_s": 12.0, "update_s": 0.6,
                "learner_rollout_s": 0.5}  # fmt: skip

    monkeypatch.setattr(ppo_throughput, "run_ppo_throughput", fake)
    assert cli.main(["bench", "--ppo", "--ppo-env-steps", "64"]) == 0
    assert calls == [{"env_steps": 64}]
    assert "env-only 80.0 steps/s, PPO 68.0 steps/s, ratio PPO/env-only = 0.85" in capsys.readouterr().out
    assert ppo_throughput.PPO_SCRIPT == PPO


def test_run_stopped_at_a_budget_keeps_its_schedule_and_refuses_to_run_past_it(tmp_path):
    """``--stop-at-timesteps``: an equal-budget comparison stopped short of the schedule the run continues on."""
    cmd = [sys.executable, str(PPO), "--variant", "global", "--total-timesteps", "640", "--checkpoint-every", "5"]
    cmd += ["--board-tilt-deg", "0", "0"] + TINY + ["--runs-dir", str(tmp_path), "--run-name", "budget"]
    done = subprocess.run(cmd + ["--stop-at-timesteps", "192"], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    ckpts = tmp_path / "budget" / "checkpoints"
    last = torch.load(ckpts / "last.pt", weights_only=True)
    # stopped at the first update past the budget, checkpointed although 3 is no multiple of --checkpoint-every
    assert (last["update"], last["global_step"]) == (3, 192)
    assert torch.equal(
        torch.load(ckpts / "step_192.pt", weights_only=True)["model"]["actor_logstd"], last["model"]["actor_logstd"]
    )
    # the learning rate of update 3 of 10: annealed over --total-timesteps, not over the budget
    assert abs(last["optimizer"]["param_groups"][0]["lr"] - 3e-4 * (1 - 2 / 10)) < 1e-12
    assert list(last["config"]["board_tilt_deg"]) == [0.0, 0.0]
    again = subprocess.run(
        cmd + ["--resume", "--stop-at-timesteps", "192"], cwd=REPO, capture_output=True, text=True, timeout=600
    )
    assert again.returncode != 0 and "budget already holds 192 env steps (--stop-at-timesteps 192)" in again.stderr


def _ppo_module():
    import importlib.util

    if str(PPO.parent) not in sys.path:  # as when the script runs: its sibling modules importable
        sys.path.insert(0, str(PPO.parent))
    spec = importlib.util.spec_from_file_location("ppo_script", PPO)
    ppo = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = ppo  # the Args dataclass looks its module up there
    spec.loader.exec_module(ppo)
    return ppo


def test_board_options_fix_the_whole_board_pose_of_a_training_env():
    """``--board-tilt-deg 0 0 --board-roll-deg 0 --board-position ...``: the diagnostic board is the same pose in
    every episode (the env the learner's workers build, reset with different seeds); the default one is not."""
    ppo = _ppo_module()
    fixed = {"board_tilt_deg": (0.0, 0.0), "board_roll_deg": 0.0, "board_position": (0.5, 0.05, 0.2)}
    poses = {}
    for name, kwargs in (("fixed", fixed), ("default", {})):
        env = ppo.make_env(ppo.Args(variant="global", peg="round", **kwargs), 0)()
        poses[name] = []
        for seed in (0, 1, 2):
            env.reset(seed=seed)
            poses[name].append(env.unwrapped.board_pose[0].clone())
        env.close()
    for pose in poses["fixed"]:  # the board's model stands turned -90 deg about z at zero roll
        assert torch.allclose(pose, torch.tensor([0.5, 0.05, 0.2, 0.5**0.5, 0.0, 0.0, -(0.5**0.5)]), atol=1e-6), pose
    assert not torch.allclose(poses["default"][0], poses["default"][1])


def test_fine_tuning_on_assembly_steps_starts_from_a_peg_policy_and_trains_to_the_seat(tmp_path):
    """--task assembly_steps: AssemblyStep-v1 steps of the listed assemblies, the full-seat success, the weights and
    observation statistics of --init-from carried over (issue 25's fine-tuning row)."""
    start = REPO / "baselines" / "checkpoints" / "common_start" / "equiv_guided_seed3.pt"
    cmd = [sys.executable, str(PPO), "--task", "assembly_steps", "--assemblies", "beams", "--success", "seat"]
    cmd += ["--init-from", str(start), "--total-timesteps", "64", "--checkpoint-every", "1"]
    done = subprocess.run(
        cmd + TINY + ["--runs-dir", str(tmp_path), "--run-name", "ft"], cwd=REPO, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-3000:]
    checkpoint = torch.load(tmp_path / "ft" / "checkpoints" / "last.pt", map_location="cpu", weights_only=True)
    config = checkpoint["config"]
    assert (config["task"], config["success"], config["preset"]) == ("assembly_steps", "seat", "plan")
    assert list(config["assemblies"]) == ["beams"] and config["init_from"] == str(start)
    initial = torch.load(start, map_location="cpu", weights_only=True)["model"]
    # the peg policy's 204,800 observations counted on, plus this run's 64
    assert float(checkpoint["model"]["obs_norm.count"]) == float(initial["obs_norm.count"]) + 64
    # a checkpoint of another observation size is refused before any training
    wrong = REPO / "baselines" / "checkpoints" / "common_start" / "global_seed3.pt"
    cmd = [sys.executable, str(PPO), "--task", "assembly_steps", "--assemblies", "beams", "--init-from", str(wrong)]
    done = subprocess.run(
        cmd + TINY + ["--total-timesteps", "64", "--runs-dir", str(tmp_path), "--run-name", "wrong"],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    assert done.returncode != 0 and "obs/act sizes (24, 6), this env's (15, 6)" in done.stderr
    done = subprocess.run(
        [sys.executable, str(PPO), "--task", "assembly_steps", "--assemblies", "chair"], capture_output=True, text=True
    )
    assert done.returncode != 0 and "each one of beams, stool" in done.stderr


def test_failure_weighted_step_sampling_practises_the_steps_that_fail():
    """--step-sampling failures: a step that failed its last 20 episodes is drawn ten times as often as one that
    succeeded in all of them (the floor of 0.1), and the worker's real episodes feed those counts."""
    ppo = _ppo_module()
    env = ppo.make_env(ppo.Args(task="assembly_steps", assemblies=("beams",), step_sampling="failures"), 0)()
    mix = env.env
    assert mix.steps == [("beams", k) for k in range(4)] and np.allclose(mix.weights(), 0.25)
    env.reset(seed=0)
    first = mix.current
    for _ in range(3):  # a random policy's three steps from 10-20 mm before the joint: no success
        env.step(env.action_space.sample())
    env.reset()
    assert mix.outcomes[first] == [False]
    mix.outcomes = {step: [True] * 20 for step in mix.steps}
    mix.outcomes[("beams", 2)] = [False] * 20
    assert np.allclose(mix.weights(), np.array([0.1, 0.1, 1.0, 0.1]) / 1.3)
    drawn = []
    for seed in range(40):
        env.reset(seed=seed)
        drawn.append(mix.current[1])
    assert 20 <= drawn.count(2) <= 40, drawn  # 77 % expected
    env.close()


def test_assembly_rollouts_make_each_insertion_of_a_whole_rollout_an_episode():
    """--task assembly_rollouts: each episode is one insertion of a running Assembly-v1 rollout. A seated insertion
    ends its episode (reward 1, terminated) and the next reset goes on in the same rollout, at the next step, with the
    script between them run inside the reset; past the last step a new rollout starts, on a seed apart from the
    evaluation's; an insertion short of its seat at the horizon ends the rollout, truncated (a time limit)."""
    import gymnasium as gym

    import mani_assembly.envs  # noqa: F401  (registers the tasks)
    from mani_assembly.control.motion_tracking import MotionTracker
    from mani_assembly.evaluation.rollout import assembly_tracking
    from mani_assembly.wrappers import EquivariantWrapper

    _ppo_module()  # baselines/ on the path
    from training_envs import ROLLOUT_SEED_BASE, AssemblyRollouts

    def plumber_block_rollouts(horizon: int) -> AssemblyRollouts:  # zero error: the tracker seats every step
        kwargs = dict(pose_noise_pos=0.0, pose_noise_rot_deg=0.0, insertion_horizon=horizon)
        return AssemblyRollouts(
            lambda a: EquivariantWrapper(gym.make("Assembly-v1", assembly=a, **kwargs)), ("plumber_block",)
        )

    env = plumber_block_rollouts(100)
    wrapped = env.envs["plumber_block"]
    base = wrapped.unwrapped
    n_steps = len(base.plan.steps)
    tracker = MotionTracker(assembly_tracking())
    env.reset(seed=0)
    assert base._episode_seed is not None and int(base._episode_seed[0]) >= ROLLOUT_SEED_BASE
    for k in range(n_steps):
        assert base.inserting and env.step_index == k
        tracker.reset(k)
        for _ in range(100):
            action = wrapped.to_wrapper_action(tracker(base))
            _, reward, terminated, truncated, info = env.step(action)
            if bool(terminated[0]) or bool(truncated[0]):
                break
        assert bool(terminated[0]) and not bool(truncated[0]) and float(reward[0]) == 1.0, (k, base.report())
        assert bool(info["success"][0]) and base.step_results[k]["success"] is True
        env.reset()
    # the last seat: the script ran to its end inside that reset (a whole success), and a new rollout started
    assert env.outcomes["plumber_block"] == [True] and env.step_index == 0
    assert all(r["success"] is None for r in base.step_results)
    env.close()
    env = plumber_block_rollouts(3)
    env.reset(seed=1)
    for _ in range(3):  # holding still: no seat within the horizon
        _, reward, terminated, truncated, info = env.step(np.zeros(6, dtype=np.float32))
    assert bool(truncated[0]) and not bool(terminated[0]) and float(reward[0]) == 0.0
    assert not bool(info["success"][0]) and env.outcomes["plumber_block"] == [False] and env.current is None
    env.reset()
    assert env.step_index == 0 and env.envs["plumber_block"].unwrapped.inserting
    env.close()
