"""The typed plan: the dataclasses a plan reads into, the schema's fixed vocabularies and its error type.

Conventions (docs/plan_schema.md): metres and radians; poses ``[x, y, z, qw, qx, qy, qz]`` (world frame, qw >= 0,
SAPIEN's order); 4x4 matrices row-major; file paths absolute once read.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

PLAN_SCHEMA_VERSION = 1
"""Version of ``plan.json``, written by :func:`write_plan` and required by :func:`load_plan`. Optional fields added
later (marked "optional" in docs/plan_schema.md) do not change it; a change that breaks readers does."""
ARM_ROLES = ("inserter", "holder")
SEGMENT_KINDS = ("to_pick", "approach", "lift", "transfer", "insert", "release", "regrasp")
UNITS = "m"


class PlanFormatError(ValueError):
    """A plan or workcell file does not follow the schema; the message names the file and the field."""


@dataclass(frozen=True)
class PlanPart:
    name: str
    mesh: Path  # absolute path of the part mesh (assembled pose = mesh frame; multiply by mesh_scale for metres)
    assembled_pose: np.ndarray  # (7,) world pose of the mesh frame when assembled
    mass_kg: float
    mesh_scale: float = 1.0  # the mesh file's units in metres (1.0 for the shipped assets, 0.001 for mm CAD)
    collision_source: str = ""  # where its convex collision pieces came from (a file name, "coacd", ...)
    volume_m3: float = 0.0


@dataclass(frozen=True)
class PlanObstacles:
    """The scene a segment was planned (and is checked) against."""

    assembled: tuple[str, ...]  # parts at the assembly area
    in_fixtures: tuple[str, ...]  # parts still waiting in their fixtures
    other_arm_q: np.ndarray  # (7,) the other arm, fixed during the segment
    other_arm_finger_opening_m: float


@dataclass(frozen=True)
class PlanSegment:
    arm: str  # "inserter" or "holder"
    kind: str  # to_pick, approach, lift, transfer, insert, release, regrasp
    q: np.ndarray  # (N, 7) joint path
    finger_opening_m: float
    carrying: str | None
    obstacles: PlanObstacles | None = None


@dataclass(frozen=True)
class PlanStep:
    index: int
    moving: str
    held: str
    assembled: tuple[str, ...]  # parts already in place
    insertion_direction: np.ndarray  # (3,) unit, world
    insertion_path: np.ndarray  # (N, 7) world poses of the moving part's mesh frame, pre-insertion -> inserted
    grasp_moving: np.ndarray  # (4, 4) inserter TCP in the moving part's mesh frame
    grasp_held: np.ndarray  # (4, 4) holder TCP in the held part's mesh frame
    q_hold: np.ndarray  # (7,) holder joints during the insertion
    segments: tuple[PlanSegment, ...]
    insertion_length_m: float = 0.0  # pre-insertion pose -> assembled pose, along insertion_direction
    width_moving_m: float = 0.0  # distance between the inserting grasp's contacts
    width_held_m: float = 0.0
    stability: dict = field(default_factory=dict)  # the planner's SAPIEN check of the held subassembly


@dataclass(frozen=True)
class PlanFixture:
    part: str
    stl: Path
    pose: np.ndarray  # (7,) fixture frame in the world
    part_pose: np.ndarray  # (7,) the part's mesh frame in the world, resting in the fixture
    pocket_depth_m: float = 0.0
    size_m: np.ndarray = field(default_factory=lambda: np.zeros(3))  # block x, y, height
    drop_settle_m: float = 0.0
    lift_clear: bool = False


@dataclass(frozen=True)
class Plan:
    name: str
    path: Path
    parts: tuple[PlanPart, ...]
    steps: tuple[PlanStep, ...]
    first_part: str
    first_grasp: np.ndarray
    fixtures: tuple[PlanFixture, ...]
    setup: tuple[PlanSegment, ...]
    workcell: Path
    raw: dict[str, Any]
    assembly_frame: np.ndarray = field(default_factory=lambda: np.eye(4))  # (4, 4) CAD frame -> world, assembled
    collision: Path | None = None  # convex collision pieces per part (CAD frame, metres) for the physics
    fixture_collision: Path | None = None  # convex pieces per fixture (fixture frame)
    planning_collision: Path | None = None  # optional: the pieces the planner's physics checks used, if not those
    seed: int = 0
    orientation: str = "as_modelled"
    clearance_m: float | None = None  # optional: the per-side gap the physics pieces keep at mating pairs
    transit_clearance_m: float | None = None  # optional: what the RRT transits keep from what the other arm holds

    @property
    def sequence(self) -> list[str]:
        return [self.first_part] + [s.moving for s in self.steps]

    def part(self, name: str) -> PlanPart:
        for p in self.parts:
            if p.name == name:
                return p
        raise KeyError(f"{self.path}: no part {name!r} (parts: {', '.join(p.name for p in self.parts)})")

    def fixture(self, part: str) -> PlanFixture:
        for f in self.fixtures:
            if f.part == part:
                return f
        raise KeyError(f"{self.path}: no fixture for {part!r}")
