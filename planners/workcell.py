"""The two-arm workcell, defined once in ``tasks/workcell.json`` and read by the planner and the envs."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import fcl
import numpy as np

from mani_assembly.paths import tasks_dir
from planners.collide import Body
from planners.robot import PandaArm

ROLES = ("inserter", "holder")


def pose_to_matrix(pose: list[float] | np.ndarray) -> np.ndarray:
    """``[x, y, z, qw, qx, qy, qz]`` (SAPIEN convention) -> 4x4."""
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
    r = np.asarray(m[:3, :3])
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
    return [round(float(v), 9) + 0.0 for v in [*m[:3, 3], *q]]


@dataclass
class Workcell:
    """Arms (by role), the table, the assembly area and the pick area, all in the world frame (metres)."""

    source: Path
    arms: dict[str, PandaArm]
    table_center: np.ndarray
    table_size: np.ndarray
    assembly_pose: np.ndarray
    pick_center: np.ndarray
    pick_size: np.ndarray
    home_q: np.ndarray
    doc: dict

    def table_body(self) -> Body:
        return Body([fcl.Box(*self.table_size)]).set_pose(_translation(self.table_center))


def _translation(p) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = p
    return m


def load_workcell(path: str | Path | None = None) -> Workcell:
    path = Path(path) if path else tasks_dir() / "workcell.json"
    doc = json.loads(path.read_text())
    if doc.get("schema_version") != 1 or doc.get("units") != "m":
        raise ValueError(f"{path}: expected schema_version 1 in metres")
    missing = [r for r in ROLES if r not in doc["arms"]]
    if missing:
        raise ValueError(f"{path}: arms {missing} missing (need roles: {', '.join(ROLES)})")
    arms = {role: PandaArm(role, pose_to_matrix(doc["arms"][role]["base_pose"])) for role in ROLES}
    return Workcell(
        source=path,
        arms=arms,
        table_center=np.asarray(doc["table"]["center"], dtype=np.float64),
        table_size=np.asarray(doc["table"]["size"], dtype=np.float64),
        assembly_pose=pose_to_matrix(doc["assembly_area"]["pose"]),
        pick_center=np.asarray(doc["pick_area"]["center"], dtype=np.float64),
        pick_size=np.asarray(doc["pick_area"]["size"], dtype=np.float64),
        home_q=np.asarray(doc["home_q"], dtype=np.float64),
        doc=doc,
    )
