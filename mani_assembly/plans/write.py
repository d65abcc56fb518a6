"""Writing a plan: the document's entries, built from the planner's arrays, and the writer that refuses to write
anything :func:`~mani_assembly.plans.read.parse_plan` would reject."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mani_assembly.plans.model import PLAN_SCHEMA_VERSION, UNITS, PlanFormatError
from mani_assembly.plans.poses import matrix_to_pose, rounded
from mani_assembly.plans.read import parse_plan


def relpath(path: str | Path, start: str | Path) -> str:
    """``path`` relative to the folder ``start``, with forward slashes (how every path in a plan is written)."""
    return Path(os.path.relpath(Path(path).resolve(), Path(start).resolve())).as_posix()


def part_entry(
    name: str,
    mesh: str,
    mesh_scale: float,
    collision_source: str,
    assembled: np.ndarray,
    volume_m3: float,
    density_kg_m3: float,
) -> dict:
    """One ``parts[]`` entry; ``assembled`` is the 4x4 mesh frame -> world when assembled."""
    return {
        "name": name,
        "mesh": mesh,
        "mesh_scale": mesh_scale,
        "collision_source": collision_source,
        "assembled_pose": matrix_to_pose(assembled),
        "volume_m3": round(float(volume_m3), 12),
        "mass_kg": round(float(volume_m3) * density_kg_m3, 9),
    }


def fixture_entry(
    part: str,
    pose: np.ndarray,
    part_pose: np.ndarray,
    pocket_depth_m: float,
    size_m: np.ndarray,
    drop_settle_m: float,
    lift_clear: bool,
) -> dict:
    """One ``fixtures[]`` entry; ``pose`` and ``part_pose`` are 4x4 (world)."""
    return {
        "part": part,
        "stl": f"fixtures/{part}.stl",
        "pose": matrix_to_pose(pose),
        "part_pose": matrix_to_pose(part_pose),
        "pocket_depth_m": round(float(pocket_depth_m), 6),
        "size_m": rounded(size_m, 6),
        "drop_settle_m": round(float(drop_settle_m), 6),
        "lift_clear": bool(lift_clear),
    }


def segment_entry(
    arm: str,
    kind: str,
    path: Sequence[np.ndarray],
    opening: float,
    carrying: str | None,
    assembled: Iterable[str],
    waiting: Iterable[str],
    other_q: np.ndarray,
    other_opening: float,
) -> dict:
    """One joint-space segment (``setup[]`` or ``steps[].segments[]``) and the scene it was planned against."""
    return {
        "arm": arm,
        "kind": kind,
        "finger_opening_m": round(float(opening), 6),
        "carrying": carrying,
        "obstacles": {
            "assembled": sorted(assembled),
            "in_fixtures": sorted(waiting),
            "other_arm_q": rounded(other_q),
            "other_arm_finger_opening_m": round(float(other_opening), 6),
        },
        "q": [rounded(q) for q in path],
    }


def step_entry(
    index: int,
    moving: str,
    held: str,
    assembled: Iterable[str],
    direction: np.ndarray,
    length_m: float,
    path: Sequence[np.ndarray],
    grasp_moving: np.ndarray,
    width_moving_m: float,
    grasp_held: np.ndarray,
    width_held_m: float,
    q_hold: np.ndarray,
    stability: dict,
    segments: list[dict],
) -> dict:
    """One ``steps[]`` entry; ``path`` is the moving part's 4x4 poses (world), grasps are 4x4 TCP-in-part."""
    return {
        "index": index,
        "moving": moving,
        "held": held,
        "assembled": sorted(assembled),
        "insertion_direction": rounded(direction),
        "insertion_length_m": round(float(length_m), 6),
        "insertion_path": [matrix_to_pose(m) for m in path],
        "grasp_moving": {"arm": "inserter", "tcp_in_part": rounded(grasp_moving), "width_m": round(width_moving_m, 6)},
        "grasp_held": {
            "arm": "holder",
            "tcp_in_part": rounded(grasp_held),
            "width_m": round(width_held_m, 6),
            "q": rounded(q_hold),
        },
        "stability": stability,
        "segments": segments,
    }


def plan_document(
    assembly: str,
    seed: int,
    workcell: str,
    parts_folder: str,
    collision: str,
    orientation: str,
    assembly_frame: np.ndarray,
    parts: list[dict],
    first_part: str,
    first_grasp: np.ndarray,
    fixtures: list[dict],
    setup: list[dict],
    steps: list[dict],
    summary: dict,
    **optional: Any,
) -> dict:
    """The whole plan document (paths relative to the plan's folder); ``optional`` adds the optional top-level
    fields of docs/plan_schema.md (``planning_collision``, ``clearance_m``, ``poses_file``, ``units_in``,
    ``transit_clearance_m``)."""
    unknown = set(optional) - OPTIONAL_TOP_LEVEL
    if unknown:
        known = sorted(OPTIONAL_TOP_LEVEL)
        raise PlanFormatError(f"plan_document: unknown optional fields {sorted(unknown)} (known: {known})")
    doc = {
        "schema_version": PLAN_SCHEMA_VERSION,
        "units": UNITS,
        "assembly": assembly,
        "seed": seed,
        "workcell": workcell,
        "parts_folder": parts_folder,
        "collision": collision,
        "assembly_orientation": orientation,
        "assembly_frame": rounded(assembly_frame),
        "parts": parts,
        "first_part": {"part": first_part, "grasp": {"arm": "holder", "tcp_in_part": rounded(first_grasp)}},
        "fixtures": fixtures,
        "setup": setup,
        "steps": steps,
        "summary": summary,
    }
    doc.update({k: v for k, v in optional.items() if v is not None})
    return doc


OPTIONAL_TOP_LEVEL = {"planning_collision", "clearance_m", "poses_file", "units_in", "transit_clearance_m"}


def dumps_plan(doc: Mapping[str, Any]) -> str:
    """The plan as written to disk: sorted keys, one-space indent, trailing newline."""
    return json.dumps(doc, indent=1, sort_keys=True) + "\n"


def write_plan(path: str | Path, doc: Mapping[str, Any]) -> Path:
    """Validate ``doc`` (as if it were read from ``path``) and write it; refuses to write a malformed plan."""
    path = Path(path)
    parse_plan(json.loads(json.dumps(doc)), path)  # what a reader will see, JSON round-trip included
    path.write_text(dumps_plan(doc))
    return path
