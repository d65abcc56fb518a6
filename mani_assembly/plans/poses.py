"""Poses as the plan files write them: ``[x, y, z, qw, qx, qy, qz]`` (SAPIEN's order, qw >= 0) <-> 4x4 matrices,
and the rounding every written array goes through."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def pose_to_matrix(pose: Sequence[float] | np.ndarray) -> np.ndarray:
    """``[x, y, z, qw, qx, qy, qz]`` (SAPIEN convention) -> 4x4; the quaternion is normalised."""
    x, y, z, w, qx, qy, qz = (float(v) for v in pose)
    n = np.sqrt(w * w + qx * qx + qy * qy + qz * qz)
    w, qx, qy, qz = w / n, qx / n, qy / n, qz / n
    rot = np.array(
        [
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * w), 2 * (qx * qz + qy * w)],
            [2 * (qx * qy + qz * w), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * w)],
            [2 * (qx * qz - qy * w), 2 * (qy * qz + qx * w), 1 - 2 * (qx * qx + qy * qy)],
        ]
    )
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rot, [x, y, z]
    return m


def matrix_to_pose(m: np.ndarray) -> list[float]:
    """4x4 -> ``[x, y, z, qw, qx, qy, qz]`` with qw >= 0, rounded to 1e-9."""
    r = np.asarray(m)[:3, :3]
    tr = np.trace(r)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = [0.0] * 4
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q = np.asarray(q)
    q = q / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    return [round(float(v), 9) + 0.0 for v in [*np.asarray(m)[:3, 3], *q]]


def rotation_angle(m: np.ndarray) -> float:
    """The angle (rad, 0..pi) of the rotation in ``m`` (3x3, or the rotation block of a 4x4)."""
    r = np.asarray(m)[:3, :3]
    return float(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1)))


def rounded(a: Any, digits: int = 9) -> list:
    """An array as nested lists rounded to ``digits`` (no ``-0.0``): how every array is written."""
    return (np.round(np.asarray(a, dtype=np.float64), digits) + 0.0).tolist()
