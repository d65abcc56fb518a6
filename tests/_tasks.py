"""A check the CAD tests share: every step of a plan inserts as an ``AssemblyStep-v1`` task."""

from __future__ import annotations

from pathlib import Path

import pytest

from mani_assembly.plans import load_plan


def assert_every_step_inserts(plan_dir: Path, seed: int = 1) -> None:
    """Each step of the plan in ``plan_dir``, floating gripper, zero in-hand error, zero-noise motion tracking from
    ``seed``: the first success within the tracker's budget, or an assertion naming the part, its depth and offset."""
    gym = pytest.importorskip("gymnasium")
    import mani_assembly.envs  # noqa: F401
    from mani_assembly.control.motion_tracking import track_until_success

    for step in load_plan(plan_dir).steps:
        env = gym.make(
            "AssemblyStep-v1",
            plan=str(plan_dir),
            step=step.index,
            robot_uids="floating_panda_gripper",
            pose_noise_pos=0.0,
            pose_noise_rot_deg=0.0,
        )
        env.reset(seed=seed)
        info = track_until_success(env)
        assert bool(info["success"][0]), (step.moving, {k: float(info[k][0]) for k in ("depth", "lateral")})
        env.close()
