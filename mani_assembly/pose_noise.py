"""The paper's 4 mm / 4 deg pose noise and its two readings, free of torch.

The insertion core, the command-line parsers, evaluation and the leaderboard all take their names and sizes from
here, so that a parser can offer the choices without importing the simulator.
"""

from __future__ import annotations

from types import MappingProxyType

NOISE_MODES = ("in_hand", "observation")
"""Readings of the paper's pose noise: ``in_hand``, a physical error between the planned and the true grasp (the
controller believes the planned one; the true part pose is observed); ``observation``, an exact grasp whose observed
pose is off by a per-episode error that every controller sees alike (the true pose is hidden)."""

BENCHMARK_NOISE_MODE = "observation"
"""The reading that Table 1's main rows and ``mani-assembly evaluate`` use by default (the paper's words: noise "to
the pose of the object to be inserted")."""

POSE_NOISE = MappingProxyType({"position_m": 0.004, "rotation_deg": 4.0})
"""The full error (``noise=1``): 4 mm of translation and 4 deg of rotation."""


def env_pose_noise(fraction: float) -> dict[str, float]:
    """The insertion envs' keyword arguments for ``fraction`` of :data:`POSE_NOISE` (``noise`` on the commands)."""
    return {
        "pose_noise_pos": POSE_NOISE["position_m"] * fraction,
        "pose_noise_rot_deg": POSE_NOISE["rotation_deg"] * fraction,
    }


def check_noise_mode(noise_mode: str, task_id: str | None = None) -> str:
    """``noise_mode`` if it is one of :data:`NOISE_MODES`, else a ValueError naming them (and the task, if given)."""
    if noise_mode not in NOISE_MODES:
        prefix = f"{task_id}: " if task_id else ""
        raise ValueError(f"{prefix}noise_mode {noise_mode!r} is not one of: {', '.join(NOISE_MODES)}")
    return noise_mode
