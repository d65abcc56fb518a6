"""``mani-assembly demos``: demonstrations of a suite's step tasks in ManiSkill's trajectory format, and their replay.

Every task of a suite (a peg of ``FMBPegInsert-v1``, ``<assembly>/<step>`` of ``AssemblyStep-v1``) is built as the
evaluator builds it (:func:`~mani_assembly.evaluation.runner.task_env`, the protocol's nominal reset, the suite's
robot) and wrapped in ManiSkill's ``RecordEpisode``: one ``trajectory.h5`` + ``trajectory.json`` per task and source,
laid out as ManiSkill's own demos are (``demos/<env_id>/motionplanning/trajectory.h5``), under
``DIR/<env_id>/<task>/<source>/``. Each episode (seeds ``seed_start ..``) runs to its first success or the time limit.
The files hold ``env_states`` and the actions the env took (its world-frame object deltas, whatever wrapper a
checkpoint acts through); observations are off (``obs_mode="none"``), as in ManiSkill's raw demos, because
``mani-assembly demos replay traj.h5 -o state`` converts them. The replay is ManiSkill's ``replay_trajectory``, run
after ``import mani_assembly.envs`` has registered our tasks (ManiSkill's tool imports only its own).
``mani-assembly demos videos`` writes the task cards' sample videos (``docs/videos/``). See docs/demonstrations.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from mani_assembly import protocol
from mani_assembly.protocol import DEFAULT_NOISE_MODE, SEED_START

__all__ = ["demo_source", "main", "record_suite", "record_task", "record_sample_videos", "replay"]

TRAJECTORY_NAME = "trajectory"
"""ManiSkill's name for a raw demo file; ``replay_trajectory`` names its conversions ``trajectory.<obs>.<control>...``
(so the name itself must hold no dot)."""
SAMPLE_VIDEOS = Path("docs/videos")
"""The task cards' sample videos, relative to the repository root (each task class's ``_sample_video_link``)."""


def demo_source(controller: str, noise: float, noise_mode: str = DEFAULT_NOISE_MODE) -> str:
    """The folder of one source of demonstrations: the controller's kind, the error fraction and its reading
    (``motion_tracking_noise0_in_hand``, ``hybrid_noise1_in_hand``), so tracker and hybrid demos sit side by side."""
    return f"{controller.partition(':')[0]}_noise{noise:g}_{noise_mode}"


def record_task(
    task: str,
    out: str | Path,
    controller: str = "motion_tracking",
    episodes: int = 1,
    seed_start: int = SEED_START,
    noise: float = 0.0,
    noise_mode: str = DEFAULT_NOISE_MODE,
    robot: str = "panda",
    preset: str | None = None,
    save_video: bool = False,
    bar=None,
) -> dict:
    """Record ``episodes`` demonstrations of one task with ``RecordEpisode`` into
    ``out/<env_id>/<task>/<source>/trajectory.{h5,json}`` (replacing what is there); returns the task's row of the
    summary (episodes, successes, steps, the files relative to ``out``, wall time). ``bar``: a tqdm bar to advance
    by one per episode."""
    import torch
    from mani_skill.utils.wrappers.record import RecordEpisode

    from mani_assembly.evaluation.controllers import Controller
    from mani_assembly.evaluation.runner import make_task_env

    torch.set_num_threads(1)  # one small env: extra threads would only spin
    start = time.perf_counter()
    policy = Controller(controller)
    render = {"render_mode": "rgb_array"} if save_video else {}
    env_id, env = make_task_env(task, robot, noise, noise_mode, preset, **render)
    where = Path(env_id) / task / demo_source(controller, noise, noise_mode)
    folder = Path(out) / where
    recorder = RecordEpisode(
        env,
        str(folder),
        trajectory_name=TRAJECTORY_NAME,
        save_video=save_video,
        save_on_reset=False,
        video_fps=env.unwrapped.control_freq,
        source_type=controller.partition(":")[0],
        source_desc=f"mani-assembly demos: {controller} on {task}, noise {noise:g} ({noise_mode}), robot {robot}",
    )
    acting = policy.wrap(recorder)  # the recorder sits under a checkpoint's wrapper: it keeps the env's actions
    seeds = range(seed_start, seed_start + episodes)
    successes, steps = _record_episodes(acting, policy, recorder, seeds, save_video, bar)
    recorder.close()
    return {
        "task": task,
        "env_id": env_id,
        "source": folder.name,
        "episodes": episodes,
        "successes": successes,
        "steps": steps,
        "trajectory": str(where / f"{TRAJECTORY_NAME}.h5"),
        "json": str(where / f"{TRAJECTORY_NAME}.json"),
        "wall_s": round(time.perf_counter() - start, 2),
    }


def _record_episodes(acting, policy, recorder, seeds: range, save_video: bool, bar) -> tuple[int, list[int]]:
    """An episode of ``policy`` from each seed to its end, each flushed by ``recorder`` (its video too with
    ``save_video``) and counted on ``bar``; returns the successes and each episode's control steps."""
    successes, steps = 0, []
    for seed in seeds:
        obs, _ = acting.reset(seed=seed)
        policy.reset(seed)
        n = 0
        while True:
            obs, _, terminated, truncated, info = acting.step(policy(acting, obs))
            n += 1
            if bool(terminated[0]) or bool(truncated[0]):  # success terminates; the time limit truncates
                break
        recorder.flush_trajectory()
        if save_video:
            recorder.flush_video()
        successes += int(bool(info["success"][0]))
        steps.append(n)
        if bar is not None:
            bar.update(1)
    return successes, steps


def record_suite(
    suite: str,
    out: str | Path,
    controller: str = "motion_tracking",
    episodes: int = 1,
    seed_start: int = SEED_START,
    noise: float = 0.0,
    noise_mode: str = DEFAULT_NOISE_MODE,
    robot: str | None = None,
    preset: str | None = None,
    tasks: list[str] | None = None,
    save_video: bool = False,
    progress: bool = True,
) -> dict:
    """:func:`record_task` for every task of ``suite`` (or the listed ``tasks`` of it), one after the other; writes
    and returns ``out/summary.json``: the run's settings, per task its row, and the totals (episodes, successes,
    files). ``robot`` defaults to the suite's (:func:`protocol.default_robot`), ``preset`` to the suite's."""
    from tqdm import tqdm

    known = protocol.suites()[protocol.check_suite(suite)]
    preset = protocol.check_protocol(suite, preset, noise_mode)
    protocol.check_policy(controller)
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    unknown = [t for t in tasks or () if t not in known]
    if unknown:
        raise ValueError(f"unknown task(s) {', '.join(unknown)} in suite {suite!r}; valid: {', '.join(known)}")
    tasks = list(tasks or known)
    robot = robot or protocol.default_robot(suite)
    out = Path(out)
    start = time.perf_counter()
    rows = []
    with tqdm(total=len(tasks) * episodes, unit="episode", disable=not progress) as bar:
        for task in tasks:
            bar.set_description(task)
            rows.append(
                record_task(
                    task, out, controller, episodes, seed_start, noise, noise_mode, robot, preset, save_video, bar
                )
            )
    summary = {
        "suite": suite,
        "controller": controller,
        "noise": noise,
        "noise_mode": noise_mode,
        "robot": robot,
        "preset": preset,
        "seed_start": seed_start,
        "tasks": rows,
        "episodes": sum(r["episodes"] for r in rows),
        "successes": sum(r["successes"] for r in rows),
        "files": [f for r in rows for f in (r["trajectory"], r["json"])],
        "wall_s": round(time.perf_counter() - start, 1),
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def replay(argv: list[str]) -> int:
    """ManiSkill's ``replay_trajectory`` with our tasks registered, with its own options (``--help``); the first
    argument may be the trajectory (``replay traj.h5 -o state`` for ``--traj-path traj.h5 -o state``)."""
    from mani_skill.trajectory import replay_trajectory

    import mani_assembly.envs  # noqa: F401  (registers our tasks for the tool's gym.make)

    argv = list(argv)
    if argv and not argv[0].startswith("-"):
        argv = ["--traj-path", *argv]
    replay_trajectory.main(replay_trajectory.parse_args(argv))
    return 0


# ------------------------------------------------------------------------------------------------- sample videos
def record_sample_videos(out: str | Path = SAMPLE_VIDEOS) -> dict[str, dict]:
    """The task cards' sample videos, one short mp4 per task under ~300 KB, each from the recorder that makes it
    anyway: ``FMBPegInsert-v1`` (the 3-prong peg, a Panda, zero error, seed 1) and ``AssemblyStep-v1`` (beams step 1,
    a Panda, zero error, seed 0) from :func:`record_task`'s video (the env's 512 x 384 camera), ``Assembly-v1`` (the
    beams, zero error, seed 0, its two 384 x 288 views, played at 4x) from ``make demo``'s. Returns, per task, the
    file, its size, its frames and whether the episode succeeded."""
    import tempfile

    from mani_assembly.demo import run_assembly_demo

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    done = {}
    with tempfile.TemporaryDirectory() as tmp:
        for task, seed in (("three_prong", 1), ("beams/1", 0)):
            row = record_task(task, tmp, seed_start=seed, robot="panda", save_video=True)
            video = next((Path(tmp) / row["trajectory"]).parent.glob("*.mp4"))
            done[row["env_id"]] = _reencode(video, out / f"{row['env_id']}.mp4") | {"success": row["successes"] == 1}
        speed = 4
        summary = run_assembly_demo(assembly="beams", seed=0, out_dir=Path(tmp) / "assembly", frame_every=speed)
        done["Assembly-v1"] = _reencode(Path(summary["video"]), out / "Assembly-v1.mp4", speed) | {
            "success": summary["whole_success"]
        }
    return done


def _reencode(source: Path, path: Path, speed: int = 1) -> dict:
    """``source`` with every ``speed``-th frame kept at the same frame rate and the last held for a second, in
    H.264 at a high constant rate factor: a few seconds of these plain scenes in well under 300 KB."""
    import imageio.v2 as imageio

    reader = imageio.get_reader(source)
    fps = int(round(reader.get_meta_data()["fps"]))
    frames = [f for i, f in enumerate(reader) if i % speed == 0]
    reader.close()
    frames += [frames[-1]] * fps
    imageio.mimsave(path, frames, fps=fps, macro_block_size=16, ffmpeg_params=["-crf", "32", "-preset", "slow"])
    return {"video": str(path), "kib": round(path.stat().st_size / 1024, 1), "frames": len(frames)}


# ------------------------------------------------------------------------------------------------- the command
def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["replay"]:
        return replay(argv[1:])
    if argv[:1] == ["videos"]:
        parser = argparse.ArgumentParser(prog="mani-assembly demos videos", description=record_sample_videos.__doc__)
        parser.add_argument("--out", default=str(SAMPLE_VIDEOS), help=f"folder (default: {SAMPLE_VIDEOS})")
        args = parser.parse_args(argv[1:])
        for env_id, row in record_sample_videos(args.out).items():
            print(f"{env_id}: {row['video']}, {row['kib']} KiB, {row['frames']} frames, success {row['success']}")
        return 0
    parser = argparse.ArgumentParser(
        prog="mani-assembly demos",
        description=__doc__,
        epilog="mani-assembly demos replay TRAJ.h5 [ManiSkill's replay_trajectory options]: replay or convert; "
        "mani-assembly demos videos [--out DIR]: the task cards' sample videos",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--suite", default="fmb", help="fmb, assemblies, or one assembly (beams, drone, ...)")
    parser.add_argument("--out", required=True, help="output folder (DIR/<env_id>/<task>/<source>/trajectory.h5)")
    parser.add_argument("--controller", default="motion_tracking", help=f"one of: {', '.join(protocol.POLICY_KINDS)}")
    parser.add_argument("--episodes", type=int, default=1, help="episodes per task (seeds seed_start..)")
    parser.add_argument("--seed-start", type=int, default=SEED_START, help=f"seed of the first episode ({SEED_START})")
    parser.add_argument(
        "--noise", type=float, default=0.0, help="fraction of the 4 mm / 4 deg pose error (default 0; 1: the protocol)"
    )
    parser.add_argument(
        "--noise-mode", choices=protocol.NOISE_MODES, default=DEFAULT_NOISE_MODE, help="where the error goes"
    )
    parser.add_argument("--robot", default=None, help="default: panda for fmb, floating_panda_gripper for steps")
    parser.add_argument("--preset", default=None, help="the geometry (default: the suite's, as evaluate's)")
    parser.add_argument("--tasks", default=None, help="comma-separated subset of the suite's tasks (default: all)")
    parser.add_argument("--video", action="store_true", help="also save RecordEpisode's mp4 per episode (renders)")
    args = parser.parse_args(argv)
    try:
        summary = record_suite(
            args.suite,
            args.out,
            args.controller,
            args.episodes,
            args.seed_start,
            args.noise,
            args.noise_mode,
            args.robot,
            args.preset,
            [t for t in args.tasks.split(",") if t] if args.tasks else None,
            args.video,
        )
    except ValueError as error:
        print(f"mani-assembly demos: {error}", file=sys.stderr)
        return 2
    print(
        f"{summary['successes']}/{summary['episodes']} episodes succeeded over {len(summary['tasks'])} tasks in "
        f"{summary['wall_s']:.0f} s; {len(summary['files'])} files and summary.json under {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
