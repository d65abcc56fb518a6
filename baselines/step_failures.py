"""Why a policy fails on assembly steps: each failed episode's end state, classified.

    python baselines/step_failures.py --policy baselines/checkpoints/in_hand_hard/equiv_guided.pt \
        --tasks stool/1,gamepad/2,drone/5,drone/6 --episodes 10

Floating gripper, the default 4 mm / 4 deg error (in the grasp; ``--noise-mode`` takes the other readings), the
plan's joints (``--preset paper``: the bevelled ones), seeds 0..N-1, up to 100 control steps, the episode ending
at its first success. A failure is ``beside the joint`` (past the entry but > 2 mm off the axis), ``tilted`` (> 10
deg), ``never entered`` (the part never passed the joint's entry), or ``entered, stuck short of the depth``.
"""

from __future__ import annotations

import argparse

from mani_assembly.protocol import ASSEMBLY_PRESET, DEFAULT_NOISE_MODE, NOISE_MODES


def classify(
    task: str, policy: str, episodes: int, preset: str = ASSEMBLY_PRESET, noise_mode: str = DEFAULT_NOISE_MODE
) -> dict[str, int]:
    """Counts of outcomes over ``episodes`` seeded episodes of one ``<assembly>/<step>``."""
    import gymnasium as gym
    import torch

    import mani_assembly.envs  # noqa: F401
    from mani_assembly.policies import load_policy
    from mani_assembly.wrappers import EquivariantWrapper

    torch.set_num_threads(1)
    model, _ = load_policy(policy)
    assembly, _, step = task.partition("/")
    env = EquivariantWrapper(
        gym.make(
            "AssemblyStep-v1",
            assembly=assembly,
            step=int(step),
            robot_uids="floating_panda_gripper",
            preset=preset,
            noise_mode=noise_mode,
        )
    )
    kinds: dict[str, int] = {}
    for seed in range(episodes):
        obs, _ = env.reset(seed=seed)
        deepest, kind = float("-inf"), None
        for _ in range(100):
            obs, _, _, _, info = env.step(model.act(obs))
            deepest = max(deepest, float(info["depth"][0]))
            if bool(info["success"][0]):
                kind = "success"
                break
        if kind is None:
            depth, lateral, angle = (float(info[k][0]) for k in ("depth", "lateral", "angle"))
            if depth > 0 and lateral > 0.002:
                kind = "beside the joint"
            elif angle > 0.1745:
                kind = "tilted"
            elif deepest < 0:
                kind = "never entered"
            else:
                kind = "entered, stuck short of the depth"
        kinds[kind] = kinds.get(kind, 0) + 1
    env.close()
    return kinds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", default="baselines/checkpoints/in_hand_hard/equiv_guided.pt")
    parser.add_argument("--tasks", default="stool/1,gamepad/2,drone/5,drone/6")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--preset", default="plan", help="the joints: plan (sharp, default) or paper (bevelled)")
    parser.add_argument("--noise-mode", default=DEFAULT_NOISE_MODE, help=f"one of: {', '.join(NOISE_MODES)}")
    args = parser.parse_args()
    for task in [t for t in args.tasks.split(",") if t]:
        print(task, classify(task, args.policy, args.episodes, args.preset, args.noise_mode), flush=True)


if __name__ == "__main__":
    main()
