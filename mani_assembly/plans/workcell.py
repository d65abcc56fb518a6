"""The workcell format (``tasks/workcell.json``): the two arms by role, the table, the assembly and pick areas."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mani_assembly.paths import tasks_dir
from mani_assembly.plans.model import ARM_ROLES, UNITS, PlanFormatError
from mani_assembly.plans.poses import pose_to_matrix
from mani_assembly.plans.read import FieldReader

WORKCELL_SCHEMA_VERSION = 1


@dataclass(frozen=True)
class ArmSpec:
    role: str
    robot: str
    urdf: str  # as written in the file (a path inside the mani-skill package)
    tcp_frame: str
    base_pose: np.ndarray  # (4, 4) world


@dataclass(frozen=True)
class WorkcellSpec:
    """``tasks/workcell.json`` typed: arms by role, the table, the assembly area and the pick area (world, metres)."""

    path: Path
    arms: dict[str, ArmSpec]
    table_center: np.ndarray  # (3,)
    table_size: np.ndarray  # (3,)
    assembly_pose: np.ndarray  # (4, 4)
    pick_center: np.ndarray  # (3,)
    pick_size: np.ndarray  # (2,)
    home_q: np.ndarray  # (7,)
    raw: dict[str, Any]


def load_workcell_spec(path: str | Path | None = None) -> WorkcellSpec:
    """Read and validate a workcell file (default ``tasks/workcell.json``); errors name the file and the field."""
    path = Path(path) if path else tasks_dir() / "workcell.json"
    r = FieldReader(path)
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise PlanFormatError(f"{path}: not valid JSON ({exc})") from exc
    version = r.get(doc, "schema_version", "")
    if version != WORKCELL_SCHEMA_VERSION:
        raise r.fail("schema_version", f"{version!r}, expected {WORKCELL_SCHEMA_VERSION}")
    if r.get(doc, "units", "") != UNITS:
        raise r.fail("units", f"{doc.get('units')!r}, expected {UNITS!r}")
    arms_doc = r.get(doc, "arms", "")
    missing = [role for role in ARM_ROLES if not isinstance(arms_doc, Mapping) or role not in arms_doc]
    if missing:
        raise r.fail("arms", f"roles {missing} missing (need: {', '.join(ARM_ROLES)})")
    arms = {}
    for role in ARM_ROLES:
        a, w = arms_doc[role], f"arms.{role}"
        arms[role] = ArmSpec(
            role,
            r.str_(a, "robot", w, "panda"),
            r.str_(a, "urdf", w, ""),
            r.str_(a, "tcp_frame", w, "panda_hand_tcp"),
            pose_to_matrix(r.pose(a, "base_pose", w)),
        )
    table = r.get(doc, "table", "")
    pick = r.get(doc, "pick_area", "")
    size = r.field_array(table, "size", "table", (3,))
    if np.any(size <= 0):
        raise r.fail("table.size", f"expected positive extents, got {size.tolist()}")
    return WorkcellSpec(
        path=path,
        arms=arms,
        table_center=r.field_array(table, "center", "table", (3,)),
        table_size=size,
        assembly_pose=pose_to_matrix(r.pose(r.get(doc, "assembly_area", ""), "pose", "assembly_area")),
        pick_center=r.field_array(pick, "center", "pick_area", (3,)),
        pick_size=r.field_array(pick, "size", "pick_area", (2,)),
        home_q=r.field_array(doc, "home_q", "", (7,)),
        raw=doc,
    )
