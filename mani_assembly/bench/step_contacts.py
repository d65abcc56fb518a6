"""Contact settings against the hardest assembly steps: zero-noise motion tracking under each setting.

    python -m mani_assembly.bench.step_contacts --tasks gamepad/2,drone/3 --seeds 5

For every (setting, step): seeded episodes (seeds 0..N-1) with the floating gripper, no in-hand error, grasps
within 30 deg, the tracker until success or 100 control steps; prints successes per setting and step as a markdown
table (docs/physics.md, "Assembly steps").
"""

from __future__ import annotations

import argparse

SETTINGS = {  # label -> (enable_pcm, contact_offset m, sim_freq Hz)
    "PCM on, 2 mm (the peg task's)": (True, 0.002, 250),
    "PCM on, 1 mm, 500 Hz": (True, 0.001, 500),
    "PCM on, 0.2 mm": (True, 0.0002, 250),
    "PCM off, 2 mm": (False, 0.002, 250),
    "PCM off, 0.5 mm": (False, 0.0005, 250),
    "PCM off, 0.2 mm (AssemblyStep-v1's)": (False, 0.0002, 250),
}


def successes(task: str, pcm: bool, offset: float, sim_freq: int, seeds: int) -> int:
    """Zero-noise tracked insertions of one step that succeed within 100 control steps, over ``seeds`` seeds."""
    import gymnasium as gym
    import torch

    import mani_assembly.envs  # noqa: F401
    from mani_assembly.control.motion_tracking import track_until_success
    from mani_assembly.sim.config import contact_sim_config

    torch.set_num_threads(1)
    assembly, _, step = task.partition("/")
    env = gym.make(
        "AssemblyStep-v1",
        assembly=assembly,
        step=int(step),
        pose_noise_pos=0.0,
        pose_noise_rot_deg=0.0,
        sim_freq=sim_freq,
        sim_config=contact_sim_config(sim_freq=sim_freq, contact_offset=offset, enable_pcm=pcm),
    )
    wins = 0
    for seed in range(seeds):
        env.reset(seed=seed)
        wins += int(bool(track_until_success(env)["success"][0]))
    env.close()
    return wins


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", default="gamepad/2,drone/3", help="comma-separated <assembly>/<step>")
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args(argv)
    tasks = [t for t in args.tasks.split(",") if t]
    print("| settings | " + " | ".join(tasks) + " |")
    print("|---" * (len(tasks) + 1) + "|")
    for label, (pcm, offset, freq) in SETTINGS.items():
        cells = [f"{successes(t, pcm, offset, freq, args.seeds)}/{args.seeds}" for t in tasks]
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
