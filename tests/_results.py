"""Schema-2 results documents for tests: the protocol block every hand-built document shares."""

from __future__ import annotations

from mani_assembly.evaluation.stats import wilson_interval

POSE_NOISE = {"position_m": 0.004, "rotation_deg": 4.0}


def protocol_block(robot: str, preset: str, noise_mode: str, episodes: int) -> dict:
    """The ``protocol`` of a full-horizon fmb-style evaluation from seed 0 (what ``mani-assembly evaluate`` writes)."""
    return {
        "robot": robot,
        "preset": preset,
        "noise_mode": noise_mode,
        "pose_noise": dict(POSE_NOISE),
        "horizon": 100,
        "env_horizon_limit": 100,
        "reset_mode": "nominal",
        "episodes": episodes,
        "seed_start": 0,
        "until_success": False,
    }


def task_result(successes: int, episodes: int) -> dict:
    """One task's entry in a results document: the rate, the counts and the Wilson 95 % interval."""
    return {
        "success_rate": successes / episodes,
        "episodes": episodes,
        "successes": successes,
        "ci95": list(wilson_interval(successes, episodes)),
    }
