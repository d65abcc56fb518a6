"""``mani-assembly rollout``: whole-assembly rollouts of ``Assembly-v1`` with a controller, as JSON.

Every episode runs the plan of one assembly from the parts in their fixtures to the retreat after the last insertion,
with the in-hand error carried from step to step. The controller acts only during insertions: ``motion_tracking``,
``hybrid:<checkpoint>`` (tracking, the policy where tracking stalls) or ``ppo:<checkpoint>`` (the policy alone),
exactly as in ``mani-assembly evaluate``. The JSON (``schema_version`` 1) has, per episode, ``whole_success`` and the
steps (``success``, ``reason``), and the summary rates with Wilson 95 % intervals: whole-assembly success, and per
step the rate among the episodes that reached it. Videos and trajectories come from ManiSkill's ``RecordEpisode``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from mani_assembly.cad.assemblies import ASSEMBLY_PRESETS
from mani_assembly.distributed import add_backend_arguments, map_jobs
from mani_assembly.evaluation.controllers import Controller
from mani_assembly.evaluation.runner import job_file
from mani_assembly.evaluation.stats import wilson_interval
from mani_assembly.hashing import file_sha256
from mani_assembly.protocol import (
    ASSEMBLY_PRESET,
    DEFAULT_NOISE_MODE,
    NOISE_MODES,
    POLICY_KINDS,
    TRANSIT_CONTACT_MODES,
    TRANSIT_CONTACTS,
    check_policy,
    env_pose_noise,
)

ROLLOUT_SCHEMA_VERSION = 1


def assembly_tracking():
    """The tracker's settings for whole assemblies (alone and inside the hybrid): align on the path's first 4 mm
    before entering (a part arrives off its path when its grasp closed differently from the plan), and advance at
    0.5 mm per step over the last 4 mm (a part that slides freely through its joint would pass its seat by up to a
    3 mm step, and a part left proud or pushed through jams the next one: measured on the stool and the toy car)."""
    from mani_assembly.control.motion_tracking import MotionTrackerConfig

    return MotionTrackerConfig(final_zone=0.004, align_zone=0.004)


FRAME_EVERY = 2  # render one frame every this many control steps in videos (software Vulkan: ~0.3 s a frame)


def _recorder(env, out_dir: Path, frame_every: int):
    """ManiSkill's ``RecordEpisode`` (mp4 and trajectory .h5), rendering one control step in ``frame_every`` and
    repeating that frame in between, so the video plays in simulated time at a fraction of the rendering cost."""
    from mani_skill.utils.wrappers.record import RecordEpisode

    class SparseFrameRecorder(RecordEpisode):
        def capture_image(self, infos=None):
            self._frame_calls = getattr(self, "_frame_calls", 0) + 1
            if self._frame_calls % frame_every != 1 and getattr(self, "_last_frame", None) is not None:
                return self._last_frame
            self._last_frame = super().capture_image(infos)
            return self._last_frame

    from mani_assembly.sim.settings import CONTROL_FREQ

    return SparseFrameRecorder(
        env, str(out_dir), save_trajectory=True, save_video=True, video_fps=CONTROL_FREQ, source_type="mani-assembly"
    )


def failure_text(failure: dict | None) -> str:
    """A rollout's first failure (``summary["failure"]``) in words: ``step k: reason (detail)``."""
    f = failure or {}
    return f"step {f.get('step')}: {f.get('reason')} ({f.get('detail')})"


def run_rollouts(
    assembly: str | None = None,
    plan: str | None = None,
    controller: str = "motion_tracking",
    episodes: int = 1,
    seed: int = 0,
    noise: float = 1.0,
    insertion_horizon: int = 100,
    video_dir: str | Path | None = None,
    frame_every: int = FRAME_EVERY,
    progress: bool = True,
    noise_mode: str = DEFAULT_NOISE_MODE,
    preset: str = ASSEMBLY_PRESET,
    transit_contacts: str = TRANSIT_CONTACTS,
    episodes_per_job: int | None = None,
    workers: int = 2,
    backend: str = "local",
    address: str | None = None,
    resume: str | Path | None = None,
) -> dict:
    """Run ``episodes`` rollouts (seeds ``seed .. seed + episodes - 1``); returns the results document. ``preset``: the
    joint geometry, ``plan`` (sharp holes) or ``paper`` (2 mm lead-ins); ``transit_contacts``: ``record`` or
    ``fail`` on a transit contact the plan does not expect (``Assembly-v1``'s option).

    The seeds run as jobs of ``episodes_per_job`` consecutive seeds (default: all in one job, here in this process)
    on ``backend`` (:mod:`mani_assembly.distributed`), one env each, the episodes merged in seed order. ``Assembly-v1``
    rebuilds its scene at every reset, so an episode does not depend on the episodes before it in its env, nor the
    document on the split (tests/test_assembly_env.py). ``resume``: a folder keeping each job's episodes as it
    finishes, for a rerun to skip."""
    common = dict(
        assembly=assembly,
        plan=None if plan is None else str(plan),
        controller=controller,
        noise=noise,
        insertion_horizon=insertion_horizon,
        video_dir=None if video_dir is None else str(video_dir),
        frame_every=frame_every,
        noise_mode=noise_mode,
        preset=preset,
        transit_contacts=transit_contacts,
    )
    jobs = _rollout_jobs(common, seed, episodes, episodes_per_job, progress)
    name = assembly or Path(plan or "plan").name
    paths = None if resume is None else [Path(resume) / job_file(f"{name}-{j['seed']}", j, controller) for j in jobs]
    parts = map_jobs(
        _rollout_job,
        jobs,
        backend=backend,
        address=address,
        workers=min(workers, len(jobs)),
        result_paths=paths,
        desc="rollout jobs",
        quiet=not progress or len(jobs) == 1,
    )
    records = [r for part in parts for r in part["records"]]
    return results_document(
        parts[0]["assembly"], controller, noise, insertion_horizon, records, parts[0]["moving"], noise_mode, preset
    )


def _rollout_jobs(common: dict, seed: int, episodes: int, episodes_per_job: int | None, progress: bool) -> list[dict]:
    """The seeds ``seed .. seed + episodes - 1`` as jobs of ``episodes_per_job`` consecutive seeds (default: one job),
    each with the ``common`` settings."""
    size = episodes if episodes_per_job is None else episodes_per_job
    if size < 1 or episodes < 1:
        raise ValueError(f"episodes ({episodes}) and episodes_per_job ({episodes_per_job}) must be positive")
    jobs = [
        {**common, "seed": s, "episodes": min(size, seed + episodes - s), "progress": progress}
        for s in range(seed, seed + episodes, size)
    ]
    if common["video_dir"] and len(jobs) > 1:
        raise ValueError("a video records the episodes of one env: leave episodes_per_job out with video_dir")
    return jobs


def _rollout_job(job: dict) -> dict:
    """One job's rollouts: ``episodes`` seeds from ``seed`` in one env; the episode records, the plan's name and its
    moving parts."""
    import gymnasium as gym
    import torch
    from tqdm import tqdm

    import mani_assembly.envs  # noqa: F401  (registers the tasks)

    torch.set_num_threads(1)
    runner = Controller(job["controller"], assembly_tracking())
    kwargs = dict(assembly=job["assembly"]) if job["assembly"] is not None else dict(plan=job["plan"])
    env = gym.make(
        "Assembly-v1",
        **kwargs,
        **env_pose_noise(job["noise"]),
        noise_mode=job["noise_mode"],
        preset=job["preset"],
        insertion_horizon=job["insertion_horizon"],
        transit_contacts=job["transit_contacts"],
        render_mode="rgb_array" if job["video_dir"] else None,
    )
    base = env.unwrapped
    if job["video_dir"]:
        env = _recorder(env, Path(job["video_dir"]), job["frame_every"])
    env = runner.wrap(env)
    records = []
    for s in tqdm(
        range(job["seed"], job["seed"] + job["episodes"]),
        desc=f"{base.plan.name} {job['controller'].split(':')[0]}",
        unit="rollout",
        disable=not job["progress"],
    ):
        start, cpu = time.perf_counter(), time.process_time()
        obs, _ = env.reset(seed=s)
        while True:
            if base.insertion_started:  # a new insertion: the controller and the wrapper's frame start afresh
                runner.reset(s * 1000 + int(base.current_step))  # the random floor: one stream per step
                if hasattr(env, "_on_reset"):
                    env._on_reset()
                    obs = env.observation()
            action = runner(env, obs) if base.inserting else torch.zeros((1, 6))
            obs, _, terminated, truncated, info = env.step(action)
            if bool(terminated) or bool(truncated):
                break
        report = base.report()
        if bool(truncated) and report["failure"] is None and not report["whole_success"]:
            report["failure"] = {"step": int(info["step"][0]), "reason": "timeout", "detail": "episode time limit"}
        records.append({"seed": s, **report, "wall_s": time.perf_counter() - start, "cpu_s": time.process_time() - cpu})
    env.close()
    return {"assembly": base.plan.name, "moving": [s.moving for s in base.plan.steps], "records": records}


def results_document(
    assembly: str,
    controller: str,
    noise: float,
    horizon: int,
    records: list,
    moving: list,
    noise_mode: str = DEFAULT_NOISE_MODE,
    preset: str = ASSEMBLY_PRESET,
) -> dict:
    """The rollout results: episodes, and summary rates with Wilson intervals."""
    n = len(records)
    whole = sum(r["whole_success"] for r in records)
    steps = [_step_summary(records, k, name) for k, name in enumerate(moving)]
    rates = [s["rate"] for s in steps]
    return {
        "schema_version": ROLLOUT_SCHEMA_VERSION,
        "task": "Assembly-v1",
        "assembly": assembly,
        "controller": controller,
        # the bytes behind a checkpoint path, which a shipped name like equiv_guided.pt does not pin down
        "checkpoint_sha256": file_sha256(path) if (path := controller.partition(":")[2]) else None,
        "protocol": {
            "robots": "two panda (workcell.json)",
            "noise_fraction": noise,
            "noise_mode": noise_mode,
            "preset": preset,
            "pose_error": f"{4 * noise:g} mm / {4 * noise:g} deg per step, " + _error_place(noise_mode),
            "insertion_horizon": horizon,
            "seeds": [r["seed"] for r in records],
        },
        "episodes": records,
        "summary": {
            "episodes": n,
            "whole_success": whole,
            "whole_rate": whole / n if n else None,
            "whole_wilson95": list(wilson_interval(whole, n)) if n else None,
            "steps": steps,
            "product_of_step_rates": float(np.prod(rates)) if all(r is not None for r in rates) else None,
            "median_wall_s": float(np.median([r["wall_s"] for r in records])) if n else None,
            "median_sim_time_s": float(np.median([r["sim_time_s"] for r in records])) if n else None,
        },
    }


def _step_summary(records: list, k: int, moving: str) -> dict:
    """Step ``k``'s rate among the episodes that reached it, its Wilson interval and its failures by reason."""
    reached = [r for r in records if r["steps"][k]["success"] is not None]
    ok = sum(1 for r in reached if r["steps"][k]["success"])
    reasons: dict[str, int] = {}
    for r in reached:
        if not r["steps"][k]["success"]:
            reasons[r["steps"][k]["reason"]] = reasons.get(r["steps"][k]["reason"], 0) + 1
    return {
        "step": k,
        "moving": moving,
        "reached": len(reached),
        "success": ok,
        "rate": ok / len(reached) if reached else None,
        "wilson95": list(wilson_interval(ok, len(reached))) if reached else None,
        "failures": reasons,
    }


def _error_place(noise_mode: str) -> str:
    return {
        "in_hand": "in the grasp after the lift",
        "hidden": "in the grasp after the lift, only the believed pose observed",
        "observation": "in the observed pose of the held part",
    }[noise_mode]


def format_summary(doc: dict) -> str:
    s = doc["summary"]
    lo, hi = s["whole_wilson95"]
    lines = [
        f"{doc['assembly']} with {doc['controller']} (noise {doc['protocol']['noise_fraction']:g}, "
        f"{doc['protocol'].get('noise_mode', 'in_hand')}): whole assembly "
        f"{s['whole_success']}/{s['episodes']} = {s['whole_rate']:.2f} [{lo:.2f}, {hi:.2f}], "
        f"{s['median_sim_time_s']:.1f} s simulated, {s['median_wall_s']:.1f} s wall per rollout (median)"
    ]
    hit = [e for e in doc["episodes"] if e.get("transit_collisions")]
    if hit:
        worst = max((c for e in hit for c in e["transit_collisions"]), key=lambda c: c["force_n"])
        lines.append(
            f"  transit contacts the plan does not expect: {len(hit)} of {len(doc['episodes'])} rollouts (strongest: "
            f"step {worst['step']} {worst['segment']}, {' against '.join(worst['bodies'])}, {worst['force_n']:.0f} N)"
        )
    for step in s["steps"]:
        rate = "-" if step["rate"] is None else f"{step['rate']:.2f}"
        why = ", ".join(f"{k} {v}" for k, v in step["failures"].items())
        lines.append(f"  step {step['step']} {step['moving']:>18}: {step['success']}/{step['reached']} = {rate} {why}")
    return "\n".join(lines)


def _run_from(args: argparse.Namespace) -> dict:
    """The rollouts the command line asks for."""
    return run_rollouts(
        args.assembly,
        args.plan,
        args.controller,
        args.episodes,
        args.seed,
        args.noise,
        args.insertion_horizon,
        args.video,
        args.frame_every,
        noise_mode=args.noise_mode,
        preset=args.preset,
        transit_contacts=args.transit_contacts,
        episodes_per_job=args.episodes_per_job,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
        resume=args.resume,
    )


def _add_protocol_arguments(parser: argparse.ArgumentParser) -> None:
    """What is rolled out: the assembly or plan, the controller, the episodes, the error, the joints, the limits."""
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--assembly", help="a shipped assembly: beams, stool, plumber_block, gamepad, toy_car, drone")
    where.add_argument("--plan", help="a plan folder or plan.json (bring your own CAD)")
    parser.add_argument("--controller", default="motion_tracking", help=f"one of: {', '.join(POLICY_KINDS)}")
    parser.add_argument("--episodes", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0, help="first seed (episodes use seed .. seed + episodes - 1)")
    parser.add_argument("--noise", type=float, default=1.0, help="pose error as a fraction of 4 mm / 4 deg")
    parser.add_argument(
        "--noise-mode",
        choices=NOISE_MODES,
        default=DEFAULT_NOISE_MODE,
        help="where the error goes: the grasp after the lift (in_hand, default), the same with only the believed pose "
        "observed (hidden), or only the observed pose of the held part (observation; unranked)",
    )
    parser.add_argument(
        "--preset",
        choices=ASSEMBLY_PRESETS,
        default=ASSEMBLY_PRESET,
        help="joint geometry: the plan's sharp holes (plan, default) or a 2 mm lead-in at every joint (paper)",
    )
    parser.add_argument("--insertion-horizon", type=int, default=100, help="control steps per insertion")
    parser.add_argument(
        "--transit-contacts",
        choices=TRANSIT_CONTACT_MODES,
        default=TRANSIT_CONTACTS,
        help="a contact the plan does not expect while an arm moves (above 10 N): fail the episode with "
        "collision_in_transit (default), or record it in the JSON and go on",
    )


def _add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """How it runs: the video, the jobs, their workers and backend, resuming, the output."""
    parser.add_argument("--video", help="folder for RecordEpisode's mp4 and trajectory (renders: slower)")
    parser.add_argument("--frame-every", type=int, default=FRAME_EVERY, help="control steps per rendered frame")
    parser.add_argument(
        "--episodes-per-job",
        type=int,
        default=None,
        help="seeds per job, each job one env in its own worker (default: every episode in one env, here)",
    )
    parser.add_argument("--workers", type=int, default=2, help="worker processes, with --episodes-per-job")
    add_backend_arguments(parser)
    parser.add_argument(
        "--resume",
        default=None,
        metavar="DIR",
        help="keep each job's episodes in DIR as it finishes; run again with the same DIR to skip the jobs done",
    )
    parser.add_argument("--out", help="write the results JSON here")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mani-assembly rollout", description=__doc__)
    _add_protocol_arguments(parser)
    _add_run_arguments(parser)
    args = parser.parse_args(argv)
    try:
        check_policy(args.controller)
    except ValueError as error:
        parser.error(str(error))
    try:
        doc = _run_from(args)
    except ValueError as error:
        parser.error(str(error))
    print(format_summary(doc))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
        print(f"results: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
