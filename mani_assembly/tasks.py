"""Load an offline assembly plan: a thin re-export of :mod:`mani_assembly.plan_format`, which owns the format.

``load_plan("drone")`` reads the shipped plan; a folder or a ``plan.json`` path works too. Poses are
``[x, y, z, qw, qx, qy, qz]`` in the world frame (metres); grasps are TCP poses in the part's mesh frame, 4x4. The
schema is documented field by field in docs/plan_schema.md.
"""

from __future__ import annotations

from mani_assembly.plan_format import (
    PLAN_SCHEMA_VERSION,
    Plan,
    PlanFixture,
    PlanFormatError,
    PlanObstacles,
    PlanPart,
    PlanSegment,
    PlanStep,
    WorkcellSpec,
    load_plan,
    load_workcell_spec,
    resolve_plan_path,
)

__all__ = [
    "PLAN_SCHEMA_VERSION",
    "Plan",
    "PlanFixture",
    "PlanFormatError",
    "PlanObstacles",
    "PlanPart",
    "PlanSegment",
    "PlanStep",
    "WorkcellSpec",
    "load_plan",
    "load_workcell_spec",
    "resolve_plan_path",
]
