"""The demos. The main one (``mani-assembly demo``, ``make demo``): a whole assembly in one continuous two-arm
``Assembly-v1`` rollout, recorded by ManiSkill's ``RecordEpisode`` (mp4 and trajectory), with a PNG strip and a JSON
summary. The peg demo (``mani-assembly demo-peg``): one FMBPegInsert-v1 episode with the scripted motion tracker."""

from __future__ import annotations

import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import mani_assembly.envs  # noqa: F401  (registers the tasks, as `import mani_skill.envs` does)
from mani_assembly.control.motion_tracking import MotionTracker
from mani_assembly.protocol import ASSEMBLY_PRESET, DEFAULT_NOISE_MODE, env_pose_noise


def run_assembly_demo(
    assembly: str = "beams",
    controller: str = "motion_tracking",
    seed: int = 0,
    noise: float = 0.0,
    out_dir: Path = Path("runs/demo"),
    video: bool = True,
    frame_every: int = 2,
    noise_mode: str = DEFAULT_NOISE_MODE,
    preset: str = ASSEMBLY_PRESET,
) -> dict:
    """One whole-assembly rollout; returns (and writes) a JSON summary: outcome, per step, the video and picture.

    ``noise_mode`` is where the ``noise`` fraction of the 4 mm / 4 deg error goes (``Assembly-v1``'s option):
    ``in_hand`` (and ``hidden``) shift the grasp after the lift, ``observation`` only the held part's observed pose.
    ``preset`` is the joints' geometry: ``plan`` (sharp) or ``paper`` (the 2 mm lead-in at every joint).
    """
    from mani_assembly.evaluation.rollout import run_rollouts

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    doc = run_rollouts(
        assembly=assembly,
        controller=controller,
        episodes=1,
        seed=seed,
        noise=noise,
        video_dir=out_dir / "video" if video else None,
        frame_every=frame_every,
        progress=False,
        noise_mode=noise_mode,
        preset=preset,
    )
    episode = doc["episodes"][0]
    stem = f"assembly_{assembly}_{controller.split(':')[0]}_seed{seed}"
    summary = {
        "task": "Assembly-v1",
        "assembly": assembly,
        "controller": controller,
        "seed": seed,
        "noise_fraction": noise,
        "noise_mode": noise_mode,
        "preset": preset,
        "whole_success": episode["whole_success"],
        "steps": episode["steps"],
        "failure": episode["failure"],
        "sim_time_s": episode["sim_time_s"],
        "final_errors": episode["final_errors"],
        "wall_time_s": round(time.perf_counter() - start, 1),
    }
    if video:
        summary.update(_keep_assembly_video(out_dir, stem))
    summary_path = out_dir / f"{stem}.json"
    summary["summary"] = str(summary_path)
    summary_path.write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _keep_assembly_video(out_dir: Path, stem: str) -> dict[str, str]:
    """The rollout's video (the newest ``RecordEpisode`` wrote under ``out_dir/video``) moved to ``out_dir/stem.mp4``,
    a strip of four of its frames beside it (start, a third, two thirds, end), and the newest trajectory file."""
    import imageio.v2 as imageio

    videos = sorted((out_dir / "video").glob("*.mp4"), key=lambda p: p.stat().st_mtime)
    video_path = out_dir / f"{stem}.mp4"
    videos[-1].replace(video_path)
    reader = imageio.get_reader(video_path)
    n = reader.count_frames()
    strip = [reader.get_data(i) for i in (0, n // 3, 2 * n // 3, n - 1)]
    picture = out_dir / f"{stem}.png"
    imageio.imwrite(picture, np.concatenate(strip, axis=1))
    trajectory = sorted((out_dir / "video").glob("*.h5"))[-1]
    return {"video": str(video_path), "picture": str(picture), "trajectory": str(trajectory)}


def run_demo(
    peg: str = "hexagon",
    robot: str = "panda",
    seed: int = 0,
    noise: float = 0.0,
    out_dir: Path = Path("runs/demo"),
    video: bool = True,
    max_steps: int = 100,
) -> dict:
    """Run one tracked insertion; returns (and writes) a JSON summary with the outcome."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    env = gym.make(
        "FMBPegInsert-v1",
        peg=peg,
        robot_uids=robot,
        **env_pose_noise(noise),
        render_mode="rgb_array" if video else None,
    )
    base = env.unwrapped
    tracker = MotionTracker()
    start = time.perf_counter()
    _, info = env.reset(seed=seed)
    tracker.reset()
    frames = [_frame(env)] if video else []
    steps, success, depth = 0, False, float("nan")
    for step in range(1, max_steps + 1):
        _, _, terminated, truncated, info = env.step(tracker(base))
        steps = step
        if video:
            frames.append(_frame(env))
        success, depth = bool(info["success"][0]), float(info["depth"][0])
        if bool(terminated[0]) or bool(truncated[0]):
            break
    if video:  # hold the last frame for half a second
        frames += [frames[-1]] * 12
    stem = f"fmb_{peg}_{robot}_seed{seed}"
    summary = {
        "task": "FMBPegInsert-v1",
        "peg": peg,
        "robot": robot,
        "seed": seed,
        "noise_fraction": noise,
        "success": success,
        "depth": depth,
        "steps": steps,
        "board_pose": info["board_pose"][0].tolist() if "board_pose" in info else base.board_pose[0].tolist(),
        "insertion_axis": base.insertion_axis[0].tolist(),
        "wall_time_s": round(time.perf_counter() - start, 2),
    }
    if video:
        summary.update(_write_peg_video(frames, steps, out_dir, stem))
    summary_path = out_dir / f"{stem}.json"
    summary["summary"] = str(summary_path)
    summary_path.write_text(json.dumps(summary, indent=2) + "\n")
    env.close()
    return summary


def _write_peg_video(frames: list[np.ndarray], steps: int, out_dir: Path, stem: str) -> dict[str, str]:
    """The episode's ``frames`` as ``out_dir/stem.mp4`` (25 fps) and its start, half-way and last frame side by side
    as ``stem.png`` (the README picture)."""
    import imageio.v2 as imageio

    video_path = out_dir / f"{stem}.mp4"
    imageio.mimsave(video_path, frames, fps=25, macro_block_size=16)
    strip_path = out_dir / f"{stem}.png"
    imageio.imwrite(strip_path, np.concatenate([frames[0], frames[steps // 2], frames[steps]], axis=1))
    return {"video": str(video_path), "picture": str(strip_path)}


def run_step_pictures(
    plan: str | Path, out: str | Path, seed: int = 0, width: int = 320, height: int = 240, max_steps: int = 100
) -> dict:
    """Every step of a plan folder as ``AssemblyStep-v1`` (floating gripper, zero error, the motion tracker from
    ``seed``), drawn as one PNG: a column per step, its first frame above and its last below (the first success or
    ``max_steps``). Returns, per step, whether it inserted and its depth; writes ``out``."""
    import imageio.v2 as imageio

    from mani_assembly.control.motion_tracking import track_until_success
    from mani_assembly.plans import load_plan

    columns, steps = [], []
    for step in load_plan(plan).steps:
        env = gym.make(
            "AssemblyStep-v1",
            plan=str(plan),
            step=step.index,
            robot_uids="floating_panda_gripper",
            **env_pose_noise(0.0),
            render_mode="rgb_array",
            human_render_camera_configs=dict(width=width, height=height),
        )
        env.reset(seed=seed)
        _look_across(env.unwrapped)
        first = _frame(env)
        info = track_until_success(env, max_steps)
        columns.append(np.concatenate([first, _frame(env)], axis=0))
        steps.append(
            {
                "step": step.index,
                "moving": step.moving,
                "inserted": bool(info["success"][0]),
                "depth_mm": 1e3 * float(info["depth"][0]),
            }
        )
        env.close()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    imageio.imwrite(out, np.concatenate(columns, axis=1))
    return {"plan": str(plan), "seed": seed, "picture": str(out), "steps": steps}


def _look_across(base, distance: float = 0.2) -> None:
    """Aim the render camera at the step's joint from the side, across its insertion axis and a little above: the
    step is drawn anywhere in the workspace at each reset, so the env's fixed camera sees it small or edge-on.
    (ManiSkill keeps its render cameras in ``_human_render_cameras``; nothing public moves one after a reset.)"""
    from mani_skill.utils import sapien_utils

    goal = base.goal_pose[0, :3].cpu().numpy().astype(np.float64)
    axis = base.insertion_axis[0].cpu().numpy().astype(np.float64)
    side = np.cross(axis, [0.0, 0.0, 1.0])
    side = side / np.linalg.norm(side) if np.linalg.norm(side) > 0.3 else np.array([0.0, -1.0, 0.0])
    eye = goal + distance * (0.95 * side + 0.25 * np.array([0.0, 0.0, 1.0]) - 0.2 * axis)
    pose = sapien_utils.look_at(eye=eye.tolist(), target=goal.tolist())
    for camera in base._human_render_cameras.values():
        camera.camera.set_local_pose(pose.sp)


def _frame(env) -> np.ndarray:
    image = env.render()
    image = image.cpu().numpy() if hasattr(image, "cpu") else np.asarray(image)
    return image[0] if image.ndim == 4 else image
