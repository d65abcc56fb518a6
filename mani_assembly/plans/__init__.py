"""The one door to the plan format (``tasks/<assembly>/plan.json``) and the workcell format (``tasks/workcell.json``).

It reads, validates and writes both; the schema is documented field by field in ``docs/plan_schema.md``. The planner
writes through :func:`write_plan`, ``mani-assembly plan check`` and the environments read through :func:`load_plan`
and :func:`load_workcell_spec`. A malformed file raises :class:`PlanFormatError` (a ``ValueError``) naming the file
and the field, e.g. ``plan.json: steps[2].insertion_path: expected (N, 7) numbers, got shape (5, 6)``.

- :mod:`~mani_assembly.plans.model`: the typed plan (dataclasses), the schema version and vocabularies;
- :mod:`~mani_assembly.plans.read`: finding, validating and typing a plan;
- :mod:`~mani_assembly.plans.write`: the document's entries and the writer;
- :mod:`~mani_assembly.plans.workcell`: the workcell file;
- :mod:`~mani_assembly.plans.poses`: pose7 <-> 4x4 as the files write them;
- :mod:`~mani_assembly.plans.steps`: a geometry preset -> its collision file, and one step's scene for the
  simulator. It needs the CAD presets and FCL, so it is imported on its own (``from mani_assembly.plans.steps
  import step_scene``); everything else here is numpy only, and anything may import this package cheaply.

Conventions: metres and radians; poses ``[x, y, z, qw, qx, qy, qz]`` (world frame, qw >= 0, SAPIEN's order); 4x4
matrices row-major; file paths relative to the plan's folder (absolute ones are accepted on reading).
"""

from mani_assembly.plans.model import (
    ARM_ROLES,
    PLAN_SCHEMA_VERSION,
    SEGMENT_KINDS,
    UNITS,
    Plan,
    PlanFixture,
    PlanFormatError,
    PlanObstacles,
    PlanPart,
    PlanSegment,
    PlanStep,
)
from mani_assembly.plans.poses import matrix_to_pose, pose_to_matrix, rotation_angle, rounded
from mani_assembly.plans.read import load_plan, parse_plan, resolve_plan_path, shipped_plans, validate_plan
from mani_assembly.plans.workcell import WORKCELL_SCHEMA_VERSION, ArmSpec, WorkcellSpec, load_workcell_spec
from mani_assembly.plans.write import (
    OPTIONAL_TOP_LEVEL,
    dumps_plan,
    fixture_entry,
    part_entry,
    plan_document,
    relpath,
    segment_entry,
    step_entry,
    write_plan,
)

__all__ = [
    "ARM_ROLES",
    "OPTIONAL_TOP_LEVEL",
    "PLAN_SCHEMA_VERSION",
    "SEGMENT_KINDS",
    "UNITS",
    "WORKCELL_SCHEMA_VERSION",
    "ArmSpec",
    "Plan",
    "PlanFixture",
    "PlanFormatError",
    "PlanObstacles",
    "PlanPart",
    "PlanSegment",
    "PlanStep",
    "WorkcellSpec",
    "dumps_plan",
    "fixture_entry",
    "load_plan",
    "load_workcell_spec",
    "matrix_to_pose",
    "parse_plan",
    "part_entry",
    "plan_document",
    "pose_to_matrix",
    "rotation_angle",
    "relpath",
    "resolve_plan_path",
    "rounded",
    "segment_entry",
    "shipped_plans",
    "step_entry",
    "validate_plan",
    "write_plan",
]
