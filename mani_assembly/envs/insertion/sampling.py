"""Random draws of a task instance: independent, seeded streams and uniform rotations, translations and placements.

Every draw of an episode comes from ``episode_rng(seed, stream)`` with its own stream number, so that changing one
randomized quantity (say, the board pose) leaves the others (grasp, in-hand error, path) as they were for the seed.
"""

from __future__ import annotations

import numpy as np
import torch
from mani_skill.utils.geometry.rotation_conversions import axis_angle_to_quaternion, matrix_to_quaternion

# the streams of one episode seed
PLACEMENT, GRASP, NOISE, PATH, START = 0, 1, 2, 3, 4


def episode_rng(seed: int, stream: int) -> np.random.Generator:
    """Independent random streams per episode: placement (0), grasp (1), in-hand noise (2), path (3), start (4)."""
    return np.random.default_rng([int(seed), stream])


PRE_INSERTION_SAMPLINGS = ("uniform", "log_uniform")


def draw_pre_insertion(rng: np.random.Generator, bounds: tuple[float, float], sampling: str = "uniform") -> float:
    """A pre-insertion distance in ``bounds`` (m): ``uniform``, or ``log_uniform`` (as many draws in each factor of
    ten: a non-guided training start that reaches both the hole's mouth and the evaluation's approach)."""
    if sampling == "uniform":
        return float(rng.uniform(*bounds))
    if sampling == "log_uniform":
        return float(np.exp(rng.uniform(np.log(bounds[0]), np.log(bounds[1]))))
    raise ValueError(f"pre-insertion sampling {sampling!r} is not one of: {', '.join(PRE_INSERTION_SAMPLINGS)}")


def random_rotation(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    """Axis uniform on the sphere, angle uniform in [0, max_angle]: an axis-angle vector (rad)."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return axis * rng.uniform(0.0, max_angle)


def random_translation(rng: np.random.Generator, max_norm: float) -> np.ndarray:
    """Direction uniform on the sphere, norm uniform in [0, max_norm] (m)."""
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    return direction * rng.uniform(0.0, max_norm)


def quat_from_matrix(m: np.ndarray) -> np.ndarray:
    """wxyz quaternion of a rotation matrix (numpy in, numpy out)."""
    return matrix_to_quaternion(torch.as_tensor(m, dtype=torch.float64)).numpy()


def quat_from_axis_angle(v: np.ndarray) -> np.ndarray:
    """wxyz quaternion of an axis-angle vector (numpy in, numpy out)."""
    return axis_angle_to_quaternion(torch.as_tensor(v, dtype=torch.float64)).numpy()


def look_rotation(z_axis: np.ndarray, roll: float) -> np.ndarray:
    """A rotation matrix whose z axis is ``z_axis``, turned by ``roll`` about it (x from a fixed helper axis)."""
    z = z_axis / np.linalg.norm(z_axis)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    base = np.column_stack([x, y, z])
    c, s = np.cos(roll), np.sin(roll)
    return base @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def tilted_placement(
    rng: np.random.Generator,
    position_low: np.ndarray,
    position_high: np.ndarray,
    tilt: tuple[float, float],
    azimuth: tuple[float, float],
    roll: float,
) -> np.ndarray:
    """A pose ``[x, y, z, qw, qx, qy, qz]`` whose +z leans from vertical by a tilt uniform in ``tilt`` (rad).

    The position is uniform in the box; +z leans towards ``-azimuth`` (uniform in ``azimuth``, rad, about world +x),
    so an insertion along -z pushes away from a robot at the origin; the rotation about +z is uniform in +-``roll``.
    """
    position = rng.uniform(position_low, position_high)
    t = rng.uniform(*tilt)
    a = rng.uniform(*azimuth)
    r = rng.uniform(-roll, roll)
    axis = np.array([-np.sin(t) * np.cos(a), -np.sin(t) * np.sin(a), np.cos(t)])
    return np.concatenate([position, quat_from_matrix(look_rotation(axis, r))])
