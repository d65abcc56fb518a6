"""The two-arm workcell, defined once in ``tasks/workcell.json`` and read by the planner and the envs."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import fcl
import numpy as np

from mani_assembly.geometry.collide import Body
from mani_assembly.plans import ARM_ROLES, load_workcell_spec, matrix_to_pose, pose_to_matrix
from planners.robot import PandaArm

ROLES = ARM_ROLES
__all__ = ["ROLES", "Workcell", "load_workcell", "matrix_to_pose", "pose_to_matrix"]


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
    """The workcell file (default ``tasks/workcell.json``) read through :mod:`mani_assembly.plans`, with a
    :class:`PandaArm` per role."""
    spec = load_workcell_spec(path)
    return Workcell(
        source=spec.path,
        arms={role: PandaArm(role, arm.base_pose) for role, arm in spec.arms.items()},
        table_center=spec.table_center,
        table_size=spec.table_size,
        assembly_pose=spec.assembly_pose,
        pick_center=spec.pick_center,
        pick_size=spec.pick_size,
        home_q=spec.home_q,
        doc=spec.raw,
    )
