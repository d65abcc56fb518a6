"""PPO for generalist insertion policies (CleanRL style, one file): Global, Equiv and Equiv+Guided.

    python baselines/ppo.py --variant equiv_guided --total-timesteps 2000000
    python baselines/ppo.py --variant equiv_guided --run-name <name> --resume   # continue from the last checkpoint

One generalist over all 8 FMB pegs (a random peg per reconfiguration), grasps within 30 deg, the 4 mm / 4 deg pose
error, the paper's protocol by default: success-only reward (``--reward-mode sparse``; ``normalized_dense`` adds
potential-based shaping), the error in the grasp itself (``--noise-mode in_hand``, the protocol's; ``hidden`` also
observes only the believed pose, ``observation`` puts the error in the observed pose alone) and the ``paper`` peg
preset (a lead-in chamfer and a clearance; ``hard``: 0.5 mm, no chamfer). The envs it steps are in
``baselines/training_envs.py``; this file is the algorithm, its arguments and ``make_env``, top to bottom.
Variants (paper, Table 1):
- ``global``: world-frame observations with the goal, world-frame delta actions (:class:`GlobalWrapper`);
- ``equiv``: observations and actions in the insertion frame (:class:`EquivariantWrapper`);
- ``equiv_guided``: ``equiv`` plus path-guided resets with a success-triggered reverse curriculum.
On the CPU each env runs in its own process (``--num-envs`` processes); TensorBoard logs go to ``runs/<run-name>``,
checkpoints (tensors only, written atomically) to ``runs/<run-name>/checkpoints``. A resumed run logs
``charts/resumed_at`` at the step it resumed from and keeps the list of those steps in its checkpoint (``resumed_at``).

Fine-tuning on the assemblies (issue 25, the paper's "a little amount of data from the test scenario"):
``--task assembly_steps --assemblies beams stool ... --success seat --init-from <checkpoint>`` trains one policy on
every step of the listed assemblies (``AssemblyStep-v1``, a uniformly drawn step per episode), to the full seat,
starting from a peg generalist's weights and observation statistics (a fresh optimizer and curriculum). The
assemblies left out are the held-out ones. ``--task assembly_rollouts --success seat`` fine-tunes in the test
scenario itself: whole ``Assembly-v1`` rollouts (two Pandas, the errors carried from step to step), each insertion an
episode (``AssemblyRollouts``), on seeds apart from the evaluation's.

Throughput: ``--measure-env-sps-steps N`` first steps the same vector env N times with random actions (env-only
steps/s), then logs ``charts/sps_ratio`` = training steps/s (rollout and update) / env-only steps/s next to
``charts/SPS`` and writes both, with where the time went, to ``runs/<run-name>/throughput.json``.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
import tyro
from torch import nn, optim
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm
from training_envs import (  # a sibling: baselines/ is on the path when ppo.py runs
    AssemblyRollouts,
    AssemblyStepMix,
    NumpyEnv,
    assembly_steps,
    measure_env_sps,
)

from mani_assembly.curriculum import SuccessCurriculum
from mani_assembly.policies import MLPActorCritic
from mani_assembly.protocol import (
    ASSEMBLY_NAMES,
    DEFAULT_NOISE_MODE,
    STEP_SUCCESS_MODES,
    check_noise_mode,
    default_preset,
    suite_presets,
)

TASK_ENVS = {"fmb": "FMBPegInsert-v1", "assembly_steps": "AssemblyStep-v1", "assembly_rollouts": "Assembly-v1"}
"""Each ``--task`` and the ManiSkill env it trains on."""
TASKS = tuple(TASK_ENVS)
STEP_SAMPLINGS = ("uniform", "failures")


@dataclass
class Args:
    variant: str = "equiv_guided"
    """one of: global, equiv, equiv_guided"""
    robot: str = "floating_panda_gripper"
    """embodiment used for training (the policy acts in object space, so it transfers to other arms)"""
    task: str = "fmb"
    """what to train on: fmb (FMBPegInsert-v1, the pegs), assembly_steps (AssemblyStep-v1, every step of
    --assemblies, one drawn per episode: fine-tuning on the assemblies) or assembly_rollouts (Assembly-v1, whole
    rollouts of --assemblies on two Pandas, each insertion an episode: fine-tuning in the rollout itself)"""
    peg: str = "all"
    """fmb: an FMB peg name, or all for the generalist"""
    assemblies: tuple[str, ...] = ASSEMBLY_NAMES
    """assembly_steps, assembly_rollouts: the assemblies trained on (the rest are held out)"""
    success: str = "1cm"
    """assembly_steps: the step's success, 1cm (Table 2's) or seat (the full depth, as a whole rollout asks);
    assembly_rollouts: seat (the rollout's own)"""
    step_sampling: str = "uniform"
    """assembly_steps: how each episode's step is drawn, uniform or failures (in proportion to the step's failure
    rate over its last 20 episodes in that env worker, at least 0.1: the steps that fail get the practice);
    assembly_rollouts: how each new rollout's assembly is drawn, the same way over its whole-rollout failures"""
    init_from: str | None = None
    """start from this checkpoint's weights and observation statistics (a policy of baselines/checkpoints, or a
    run's checkpoint), with a fresh optimizer and curriculum: fine-tuning. Its obs and action sizes must match"""
    reward_mode: str = "sparse"
    """sparse (the paper's success-only reward) or normalized_dense (success plus potential-based shaping)"""
    preset: str | None = None
    """the joints: fmb, paper (the default: a lead-in chamfer and a clearance) or hard (0.5 mm clearance, no
    chamfer); assembly_steps, plan (the default: the plan's joints) or paper (a 2 mm lead-in at every joint)"""
    noise_mode: str = DEFAULT_NOISE_MODE
    """where the 4 mm / 4 deg pose error goes (mani_assembly.protocol): in_hand (the grasp itself, the
    true pose observed; the benchmark's), hidden (the grasp, only the believed pose observed) or observation (only
    the observed pose; unranked, a blind push passes it)"""
    seed: int = 1
    """seed of the run (torch, numpy, env seeds)"""
    total_timesteps: int = 1_000_000
    """environment steps to train for, over all envs"""
    stop_at_timesteps: int | None = None
    """end this invocation once the run holds this many env steps, checkpointed (also kept as
    ``checkpoints/step_<N>.pt``); the learning rate still anneals over total_timesteps, so ``--resume`` continues
    the same run: an equal-budget comparison stopped short of the schedule"""
    num_envs: int = 2
    """parallel envs, one process each on the CPU"""
    num_steps: int = 256
    """steps per env per rollout"""
    max_episode_steps: int = 100
    """episode horizon during training (the evaluation protocol's 100)"""
    pre_insertion_mm: tuple[float, float] | None = (1.0, 100.0)
    """training starts this far (mm) before the joint's entry on the planned path, for every variant (the guided
    reset runs along the same path); None: the env's 50-100 mm, the evaluation protocol's. The default, with
    log_uniform sampling and init_log_std -2, is the start the README's table measures (baselines/README.md, "Where a
    training episode starts"): an untrained policy succeeds from it in 1 of 120 episodes, and Equiv learns from it"""
    pre_insertion_sampling: str = "log_uniform"
    """how the training start's distance is drawn in pre_insertion_mm: uniform, or log_uniform (as many starts within
    each factor of ten, e.g. 1-10 mm as 10-100 mm: the hole's mouth, where exploration succeeds, and the approach)"""
    board_tilt_deg: tuple[float, float] = (0.0, 90.0)
    """the FMB board's hole axis tilt from vertical, uniform in this range (the env's default 0-90 deg); (0, 0), a
    top-down board whose insertion is the same world direction in every episode, is a diagnostic of the world-frame
    ablation (baselines/README.md, Table 1, "Global does not learn"), not a protocol anything is ranked on"""
    board_roll_deg: float = 45.0
    """the board's rotation about its hole axis, uniform in +- this (the env's default 45 deg); 0 with a top-down tilt
    and a --board-position fixes the board's whole pose: a diagnostic of the world-frame ablation, as above"""
    board_position: tuple[float, float, float] | None = None
    """a fixed board position (m, robot base frame) instead of the env's random 15 x 30 x 15 cm box; a diagnostic,
    as above"""
    reconfiguration_freq: int = 25
    """resets between reconfigurations (a new random peg); 1 is ManiSkill's evaluation protocol, slower"""
    init_log_std: float = -2.0
    """initial log standard deviation of the Gaussian policy (actions are 1 cm / 0.1 rad per unit; the clearance
    is 0.5 mm, so a wide start mostly shakes the part: with -1 no untrained episode succeeds from any start)"""
    learning_rate: float = 3e-4
    """Adam learning rate, linearly annealed to 0"""
    gamma: float = 0.97
    """discount factor"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    num_minibatches: int = 8
    """minibatches per update epoch"""
    update_epochs: int = 8
    """epochs per update"""
    clip_coef: float = 0.2
    """PPO clip coefficient"""
    ent_coef: float = 0.0
    """entropy bonus"""
    vf_coef: float = 0.5
    """value loss weight"""
    max_grad_norm: float = 0.5
    """gradient clipping"""
    target_kl: float | None = 0.1
    """stop an update early beyond this approximate KL"""
    policy_step_needs_reward: bool = True
    """take no policy-gradient step on a rollout whose env rewards are all zero (the value function still learns).
    Under the sparse reward such a rollout holds no signal, yet each minibatch's normalized advantage turns the value
    net's small errors into a full-size gradient, and 64 such steps per update walk an untrained policy away from the
    rare successes it had (baselines/README.md, "Why two sparse seeds of three never learned"). No effect when every
    step is rewarded"""
    value_warmup_updates: int = 0
    """the first this many updates of a run train the value function only (the policy as it started): fine-tuning
    on a new task (--init-from) starts with a value net fitted to the old one, whose advantages would move a good
    policy in directions that mean nothing there"""
    curriculum_step: float = 0.1
    """equiv_guided: raise of the reset lower bound per curriculum level"""
    curriculum_threshold: float = 0.8
    """equiv_guided: success rate over the last 100 training episodes that raises the level"""
    checkpoint_every: int = 10
    """updates between checkpoints"""
    run_name: str | None = None
    """run folder name under runs/ (default: env, variant, seed and time)"""
    runs_dir: str = "runs"
    """where run folders go"""
    resume: bool = False
    """continue the run named --run-name from its last checkpoint"""
    torch_threads: int = 1
    """torch intra-op threads per process (learner and each env worker): the tensors are tiny and every env has its
    own process already, so more threads only spin against each other on a small CPU"""
    measure_env_sps_steps: int = 0
    """before training, step the vector env this many times with random actions and log charts/sps_ratio (training
    steps/s over env-only steps/s); 0: off"""


def training_suite(args: Args) -> str:
    """The evaluation suite whose geometry a run trains on: ``fmb`` (the pegs) or ``assemblies`` (their steps)."""
    return "fmb" if args.task == "fmb" else "assemblies"


def training_preset(args: Args) -> str:
    """``--preset``, or the suite's default geometry (``paper`` pegs, the plans' joints)."""
    return args.preset or default_preset(training_suite(args))


def make_env(args: Args, rank: int):
    def thunk():
        import mani_assembly.envs  # noqa: F401  (registers the tasks, as `import mani_skill.envs` does)
        from mani_assembly.wrappers import EquivariantWrapper, GlobalWrapper

        torch.set_num_threads(args.torch_threads)

        guided = args.variant == "equiv_guided"
        wrapper = GlobalWrapper if args.variant == "global" else EquivariantWrapper
        common = dict(
            robot_uids=args.robot,
            reset_mode="guided" if guided else "nominal",
            reward_mode=args.reward_mode,
            preset=training_preset(args),
            noise_mode=args.noise_mode,
            obs_mode="none",  # the wrappers build the observation
        )
        if args.task == "assembly_rollouts":

            def make_rollout(assembly: str) -> gym.Env:
                kwargs = dict(assembly=assembly, preset=training_preset(args), noise_mode=args.noise_mode)
                return wrapper(gym.make("Assembly-v1", **kwargs, insertion_horizon=args.max_episode_steps))

            rollouts = AssemblyRollouts(make_rollout, tuple(args.assemblies), args.step_sampling)
            env = NumpyEnv(rollouts, False, args.max_episode_steps)
            env.action_space.seed(args.seed + rank)
            return env
        if args.task == "assembly_steps":

            def make_step(assembly: str, step: int) -> gym.Env:
                kwargs = dict(assembly=assembly, step=step, success=args.success, reconfiguration_freq=0)
                return wrapper(gym.make("AssemblyStep-v1", **kwargs, **common))

            mix = AssemblyStepMix(make_step, assembly_steps(args.assemblies), args.step_sampling)
            env = NumpyEnv(mix, guided, args.max_episode_steps)
            env.action_space.seed(args.seed + rank)
            return env
        env = gym.make(
            "FMBPegInsert-v1",
            peg=args.peg,
            reconfiguration_freq=args.reconfiguration_freq,
            **common,
            pre_insertion_sampling=args.pre_insertion_sampling,
            board_tilt_deg=tuple(args.board_tilt_deg),
            board_roll_deg=args.board_roll_deg,
            **(
                {}
                if args.board_position is None
                else {
                    "board_position_low": tuple(args.board_position),
                    "board_position_high": tuple(args.board_position),
                }
            ),
            **(
                {}
                if args.pre_insertion_mm is None
                else {"pre_insertion_range": tuple(x * 1e-3 for x in args.pre_insertion_mm)}
            ),
        )
        env = NumpyEnv(wrapper(env), guided, args.max_episode_steps)
        env.action_space.seed(args.seed + rank)
        return env

    return thunk


def save_checkpoint(path: Path, agent: nn.Module, optimizer: optim.Optimizer, state: dict) -> None:
    """Tensors and plain values only (loadable with ``weights_only=True``), written atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save({"model": agent.state_dict(), "optimizer": optimizer.state_dict(), **state}, tmp)
    os.replace(tmp, path)


def main(args: Args) -> Path:
    if args.variant not in ("global", "equiv", "equiv_guided"):
        raise ValueError(f"--variant {args.variant!r} is not one of: global, equiv, equiv_guided")
    check_noise_mode(args.noise_mode)
    if args.task not in TASKS:
        raise ValueError(f"--task {args.task!r} is not one of: {', '.join(TASKS)}")
    fmb = args.task == "fmb"
    args = replace(args, preset=training_preset(args))
    presets = suite_presets(training_suite(args))
    if args.preset not in presets:
        raise ValueError(f"--preset {args.preset!r} is not one of: {', '.join(presets)}")
    if not fmb:
        unknown = [name for name in args.assemblies if name not in ASSEMBLY_NAMES]
        if unknown or not args.assemblies:
            raise ValueError(f"--assemblies {' '.join(unknown)!r}: each one of {', '.join(ASSEMBLY_NAMES)}")
        if args.step_sampling not in STEP_SAMPLINGS:
            raise ValueError(f"--step-sampling {args.step_sampling!r} is not one of: {', '.join(STEP_SAMPLINGS)}")
        if args.task == "assembly_rollouts" and args.success != "seat":
            raise ValueError("--task assembly_rollouts: an Assembly-v1 insertion succeeds seated; pass --success seat")
        if args.success not in STEP_SUCCESS_MODES:
            raise ValueError(f"--success {args.success!r} is not one of: {', '.join(STEP_SUCCESS_MODES)}")
    if args.resume and args.run_name is None:
        raise ValueError("--resume needs --run-name of the run to continue")
    torch.set_num_threads(args.torch_threads)
    torch.distributions.Distribution.set_default_validate_args(False)  # per-step argument checks: learner time
    env_id = TASK_ENVS[args.task]
    run_name = args.run_name or f"{env_id}__{args.variant}__{args.seed}__{int(time.time())}"
    run_dir = Path(args.runs_dir) / run_name
    ckpt_path = run_dir / "checkpoints" / "last.pt"
    batch_size = args.num_envs * args.num_steps
    minibatch_size = batch_size // args.num_minibatches
    num_updates = args.total_timesteps // batch_size

    checkpoint = torch.load(ckpt_path, map_location="cpu", weights_only=True) if args.resume else None
    if checkpoint is not None and args.stop_at_timesteps is not None:
        if checkpoint["global_step"] >= args.stop_at_timesteps:
            held, stop = int(checkpoint["global_step"]), args.stop_at_timesteps
            raise ValueError(f"{run_name} already holds {held} env steps (--stop-at-timesteps {stop})")

    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    envs = gym.vector.AsyncVectorEnv(
        [make_env(args, i) for i in range(args.num_envs)],
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
        context="spawn",
    )
    obs_dim, act_dim = envs.single_observation_space.shape[0], envs.single_action_space.shape[0]
    agent = MLPActorCritic(obs_dim, act_dim, args.init_log_std)
    # fused Adam (and foreach clipping below): the update's 64 small steps ~20 % faster on a 2-core CPU
    optimizer = optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5, fused=True)
    curriculum = SuccessCurriculum(step=args.curriculum_step, threshold=args.curriculum_threshold)
    start_update, global_step, resumed_at = 1, 0, []
    if args.init_from is not None and checkpoint is None:  # fine-tuning: the weights and observation statistics
        # (not the schedule); a resumed fine-tuning run takes the same options, and its checkpoint holds the weights
        start = torch.load(args.init_from, map_location="cpu", weights_only=True)
        sizes = (int(start["config"]["obs_dim"]), int(start["config"]["act_dim"]))
        if sizes != (obs_dim, act_dim):
            raise ValueError(f"--init-from {args.init_from}: obs/act sizes {sizes}, this env's {(obs_dim, act_dim)}")
        agent.load_state_dict(start["model"])
    if checkpoint is not None:
        agent.load_state_dict(checkpoint["model"])
        optimizer.load_state_dict(checkpoint["optimizer"])
        optimizer.param_groups[0]["fused"] = True  # a checkpoint of an unfused Adam would turn it off
        curriculum.load_state_dict(checkpoint["curriculum"])
        start_update, global_step = int(checkpoint["update"]) + 1, int(checkpoint["global_step"])
        resumed_at = [*(int(s) for s in checkpoint.get("resumed_at", [])), global_step]
    config = {**asdict(args), "obs_dim": obs_dim, "act_dim": act_dim, "run_name": run_name}
    writer = SummaryWriter(str(run_dir))
    if not args.resume:
        writer.add_text(
            "hyperparameters", "|param|value|\n|-|-|\n" + "\n".join(f"|{k}|{v}|" for k, v in config.items())
        )
    else:  # mark the curve where it continues: the step, and how many times the run has resumed
        writer.add_scalar("charts/resumed_at", len(resumed_at), global_step)

    obs_buf = torch.zeros((args.num_steps, args.num_envs, obs_dim))
    act_buf = torch.zeros((args.num_steps, args.num_envs, act_dim))
    logp_buf, rew_buf, done_buf, val_buf = (torch.zeros((args.num_steps, args.num_envs)) for _ in range(4))
    envs.call("set_lower_bound", curriculum.lower_bound)
    reset_seed, env_sps = args.seed + 1000 * start_update, None
    if args.measure_env_sps_steps:  # the same envs, resets and pegs (the reset seed) as the training that follows
        env_sps = measure_env_sps(envs, args.measure_env_sps_steps, reset_seed, args.init_log_std)
    next_obs = torch.as_tensor(envs.reset(seed=reset_seed)[0], dtype=torch.float32)
    next_done = torch.zeros(args.num_envs)
    episode_successes: list[float] = []
    episode_returns: list[float] = []
    running_return = np.zeros(args.num_envs)
    progress = tqdm(range(start_update, num_updates + 1), initial=start_update - 1, total=num_updates, desc=run_name)
    start_time, start_step = time.time(), global_step
    env_time = update_time = wall = sps = 0.0

    for update in progress:
        optimizer.param_groups[0]["lr"] = args.learning_rate * (1.0 - (update - 1.0) / num_updates)
        finished: list[float] = []
        rollout_rewarded = False
        for step in range(args.num_steps):
            global_step += args.num_envs
            obs_buf[step], done_buf[step] = next_obs, next_done
            agent.obs_norm.update(next_obs)
            with torch.no_grad():
                action, logprob, _, value = agent.get_action_and_value(next_obs)
            val_buf[step], act_buf[step], logp_buf[step] = value.flatten(), action, logprob
            tick = time.perf_counter()
            obs, reward, terminations, truncations, infos = envs.step(action.clamp(-1, 1).numpy())
            env_time += time.perf_counter() - tick
            rew_buf[step] = torch.as_tensor(reward, dtype=torch.float32)
            rollout_rewarded |= bool(np.any(reward != 0))
            running_return += reward
            next_obs = torch.as_tensor(obs, dtype=torch.float32)
            next_done = torch.as_tensor(np.logical_or(terminations, truncations), dtype=torch.float32)
            for i in np.flatnonzero(next_done.numpy()):  # same-step autoreset: the outcome is in final_info
                finished.append(float(infos["final_info"]["success"][i]))
                episode_returns = (episode_returns + [float(running_return[i])])[-100:]
                running_return[i] = 0.0
            # bootstrap truncated episodes from the value of their final observation
            if truncations.any() and "final_obs" in infos:
                for i in np.flatnonzero(truncations & ~terminations):
                    with torch.no_grad():
                        final = torch.as_tensor(infos["final_obs"][i], dtype=torch.float32)[None]
                        rew_buf[step, i] += args.gamma * agent.get_value(final).item()

        tick = time.perf_counter()
        with torch.no_grad():  # generalized advantage estimation
            next_value = agent.get_value(next_obs).flatten()
            advantages = torch.zeros_like(rew_buf)
            lastgaelam = 0
            for t in reversed(range(args.num_steps)):
                nonterminal = 1.0 - (next_done if t == args.num_steps - 1 else done_buf[t + 1])
                next_val = next_value if t == args.num_steps - 1 else val_buf[t + 1]
                delta = rew_buf[t] + args.gamma * next_val * nonterminal - val_buf[t]
                advantages[t] = lastgaelam = delta + args.gamma * args.gae_lambda * nonterminal * lastgaelam
            returns = advantages + val_buf

        b_obs, b_act = obs_buf.reshape(-1, obs_dim), act_buf.reshape(-1, act_dim)
        b_logp, b_adv, b_ret = logp_buf.reshape(-1), advantages.reshape(-1), returns.reshape(-1)
        indices = np.arange(batch_size)
        policy_step = (rollout_rewarded or not args.policy_step_needs_reward) and update > args.value_warmup_updates
        for _ in range(args.update_epochs):
            np.random.shuffle(indices)
            for start in range(0, batch_size, minibatch_size):
                mb = indices[start : start + minibatch_size]
                _, newlogp, entropy, newvalue = agent.get_action_and_value(b_obs[mb], b_act[mb])
                logratio = newlogp - b_logp[mb]
                ratio = logratio.exp()
                with torch.no_grad():
                    approx_kl = ((ratio - 1) - logratio).mean()
                adv = b_adv[mb]
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)).mean()
                v_loss = 0.5 * ((newvalue.flatten() - b_ret[mb]) ** 2).mean()
                loss = args.vf_coef * v_loss
                if policy_step:
                    loss = loss + pg_loss - args.ent_coef * entropy.mean()
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm, foreach=True)
                optimizer.step()
            if args.target_kl is not None and approx_kl > args.target_kl:
                break
        update_time += time.perf_counter() - tick

        episode_successes = (episode_successes + finished)[-100:]
        if args.variant == "equiv_guided" and args.task != "assembly_rollouts" and finished:  # no guided resets there
            level = curriculum.lower_bound
            if curriculum.update(finished) != level:
                envs.call("set_lower_bound", curriculum.lower_bound)
        wall = time.time() - start_time
        sps = (global_step - start_step) / wall
        success = float(np.mean(episode_successes)) if episode_successes else 0.0
        writer.add_scalar("charts/success_once", success, global_step)
        writer.add_scalar("charts/success_at_end", success, global_step)  # episodes end on success
        if episode_returns:
            writer.add_scalar("charts/episodic_return", float(np.mean(episode_returns)), global_step)
        writer.add_scalar("charts/curriculum_lower_bound", curriculum.lower_bound, global_step)
        writer.add_scalar("charts/SPS", sps, global_step)
        if env_sps:
            writer.add_scalar("charts/sps_ratio", sps / env_sps, global_step)
        writer.add_scalar("losses/value_loss", v_loss.item(), global_step)
        writer.add_scalar("losses/policy_loss", pg_loss.item(), global_step)
        writer.add_scalar("losses/approx_kl", approx_kl.item(), global_step)
        writer.add_scalar("losses/policy_step", float(policy_step), global_step)
        writer.add_scalar("charts/policy_std", agent.actor_logstd.exp().mean().item(), global_step)
        progress.set_postfix(success=f"{success:.2f}", level=f"{curriculum.lower_bound:.1f}", sps=f"{sps:.0f}")
        stopping = args.stop_at_timesteps is not None and global_step >= args.stop_at_timesteps
        if update % args.checkpoint_every == 0 or update == num_updates or stopping:
            state = {"update": update, "global_step": global_step, "config": config, "resumed_at": resumed_at}
            save_checkpoint(ckpt_path, agent, optimizer, {**state, "curriculum": curriculum.state_dict()})
        if stopping:
            shutil.copyfile(ckpt_path, ckpt_path.with_name(f"step_{global_step}.pt"))
            break
    envs.close()
    writer.close()
    if env_sps:
        throughput = {
            "env_sps": env_sps,
            "ppo_sps": sps,
            "sps_ratio": sps / env_sps,
            "num_envs": args.num_envs,
            "num_steps": args.num_steps,
            "measure_env_sps_steps": args.measure_env_sps_steps,
            "steps_timed": global_step - start_step,
            "wall_s": wall,
            "env_step_s": env_time,  # waiting on envs.step during rollouts
            "env_sps_in_training": (global_step - start_step) / env_time if env_time else None,
            "update_s": update_time,  # GAE and the PPO epochs
            "learner_rollout_s": wall - env_time - update_time,  # inference, buffers, logging, resets
            "torch_threads": args.torch_threads,
        }
        (run_dir / "throughput.json").write_text(json.dumps(throughput, indent=2) + "\n")
        print(
            f"throughput: env-only {env_sps:.1f} steps/s, PPO {sps:.1f} steps/s, ratio {sps / env_sps:.2f} "
            f"(env.step {env_time:.1f} s, update {update_time:.1f} s, rest {wall - env_time - update_time:.1f} s)"
        )
    return ckpt_path


if __name__ == "__main__":
    main(tyro.cli(Args))
