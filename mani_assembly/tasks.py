"""Load an offline assembly plan (``tasks/<assembly>/plan.json``, schema documented in docs/plan_schema.md).

``load_plan("drone")`` reads the shipped plan; a folder or a ``plan.json`` path works too. Poses are
``[x, y, z, qw, qx, qy, qz]`` in the world frame (metres); grasps are TCP poses in the part's mesh frame, 4x4.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mani_assembly.paths import tasks_dir

PLAN_SCHEMA_VERSION = 1


@dataclass(frozen=True)
class PlanPart:
    name: str
    mesh: Path  # absolute path of the part mesh (assembled pose = mesh frame; multiply by mesh_scale for metres)
    assembled_pose: np.ndarray  # (7,) world pose of the mesh frame when assembled
    mass_kg: float
    mesh_scale: float = 1.0  # the mesh file's units in metres (1.0 for the shipped assets, 0.001 for mm CAD)


@dataclass(frozen=True)
class PlanSegment:
    arm: str  # "inserter" or "holder"
    kind: str  # to_pick, approach, lift, transfer, insert, release, regrasp
    q: np.ndarray  # (N, 7) joint path
    finger_opening_m: float
    carrying: str | None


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


@dataclass(frozen=True)
class PlanFixture:
    part: str
    stl: Path
    pose: np.ndarray  # (7,) fixture frame in the world
    part_pose: np.ndarray  # (7,) the part's mesh frame in the world, resting in the fixture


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

    @property
    def sequence(self) -> list[str]:
        return [self.first_part] + [s.moving for s in self.steps]

    def part(self, name: str) -> PlanPart:
        for p in self.parts:
            if p.name == name:
                return p
        raise KeyError(f"{self.path}: no part {name!r} (parts: {', '.join(p.name for p in self.parts)})")


def resolve_plan_path(name_or_path: str | Path) -> Path:
    """A shipped assembly name, a plan folder or a plan.json path -> the plan.json path."""
    p = Path(name_or_path)
    candidates = [p, p / "plan.json", tasks_dir() / str(name_or_path) / "plan.json"]
    for c in candidates:
        if c.is_file():
            return c
    shipped = (
        sorted(d.name for d in tasks_dir().iterdir() if (d / "plan.json").is_file()) if tasks_dir().is_dir() else []
    )
    raise FileNotFoundError(f"no plan at {name_or_path!r}; shipped plans: {', '.join(shipped) or 'none'}")


def _segment(s: dict) -> PlanSegment:
    return PlanSegment(
        s["arm"], s["kind"], np.asarray(s["q"], dtype=np.float64), float(s["finger_opening_m"]), s["carrying"]
    )


def load_plan(name_or_path: str | Path) -> Plan:
    """Read and type a plan file; raises ValueError naming the file on a schema mismatch."""
    path = resolve_plan_path(name_or_path)
    doc = json.loads(path.read_text())
    if doc.get("schema_version") != PLAN_SCHEMA_VERSION:
        raise ValueError(f"{path}: plan schema_version {doc.get('schema_version')!r}, expected {PLAN_SCHEMA_VERSION}")
    if doc.get("units") != "m":
        raise ValueError(f"{path}: units {doc.get('units')!r}, expected 'm'")
    root = path.parent
    parts = tuple(
        PlanPart(
            p["name"],
            (root / p["mesh"]).resolve(),
            np.asarray(p["assembled_pose"]),
            float(p["mass_kg"]),
            float(p.get("mesh_scale", 1.0)),
        )
        for p in doc["parts"]
    )
    steps = tuple(
        PlanStep(
            index=s["index"],
            moving=s["moving"],
            held=s["held"],
            assembled=tuple(s["assembled"]),
            insertion_direction=np.asarray(s["insertion_direction"]),
            insertion_path=np.asarray(s["insertion_path"]),
            grasp_moving=np.asarray(s["grasp_moving"]["tcp_in_part"]),
            grasp_held=np.asarray(s["grasp_held"]["tcp_in_part"]),
            q_hold=np.asarray(s["grasp_held"]["q"]),
            segments=tuple(_segment(g) for g in s["segments"]),
        )
        for s in doc["steps"]
    )
    fixtures = tuple(
        PlanFixture(f["part"], (root / f["stl"]).resolve(), np.asarray(f["pose"]), np.asarray(f["part_pose"]))
        for f in doc["fixtures"]
    )
    return Plan(
        name=doc["assembly"],
        path=path,
        parts=parts,
        steps=steps,
        first_part=doc["first_part"]["part"],
        first_grasp=np.asarray(doc["first_part"]["grasp"]["tcp_in_part"]),
        fixtures=fixtures,
        setup=tuple(_segment(g) for g in doc["setup"]),
        workcell=(root / doc["workcell"]).resolve(),
        raw=doc,
    )


__all__ = ["Plan", "PlanFixture", "PlanPart", "PlanSegment", "PlanStep", "load_plan", "resolve_plan_path"]
