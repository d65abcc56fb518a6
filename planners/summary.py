"""The plan's ``summary`` (but for its timings, which the pipeline adds): the sequence, each step's engagement on the
exact solids (a step under :data:`~mani_assembly.geometry.engagement.PLACEMENT_M` is a placement, and warned of), the
search's and the motions' counts, and the collision gate's report."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from mani_assembly.geometry.engagement import PLACEMENT_M, engaged_length_exact
from planners.parts import PartGeom
from planners.problem import SearchStats, Step

__all__ = ["PlanWarning", "plan_summary", "search_record", "step_engagement"]


class PlanWarning(UserWarning):
    """A plan that is valid but probably not what was meant (a step that only places its part)."""


def plan_summary(
    name: str, parts, problem, steps, root: str, attempts: list[dict], motions: dict, gate: list
) -> dict[str, Any]:
    """The plan's ``summary`` but for its timings: the sequence, each step's engagement (a step under
    :data:`PLACEMENT_M` is a placement, and warned of), the search's and the motions' counts (``motions``: what the
    motion stage records), the collision gate."""
    engaged = step_engagement(parts, steps, problem.T)
    _warn_placements(name, steps, engaged)
    summary = {
        "assembly": name,
        "parts": len(parts),
        "sequence": [root] + [s.part for s in steps],
        "steps": [
            {"part": s.part, "engaged_mm": round(e * 1e3, 2), "kind": "insertion" if e >= PLACEMENT_M else "placement"}
            for s, e in zip(steps, engaged, strict=True)
        ],
        **search_record(attempts, problem.stats),
        **motions,
    }
    if gate:
        summary["collision_gate"] = _gate_rows(gate)
    return summary


def search_record(attempts: list[dict], stats: SearchStats) -> dict:
    """What the summary records of the search: the orientation that planned, the evaluations in all, the counts of
    the orientation that planned, and every attempt."""
    return {
        "orientation": attempts[-1]["orientation"],
        "upward_insertions_allowed": attempts[-1]["upward_allowed"],
        "evaluations": sum(a["evaluations"] for a in attempts),
        "path_checks": stats.path_checks,
        "stability_sims": stats.stability_sims,
        "dual_arm_checks": stats.dual_arm_checks,
        "attempts": attempts,
    }


def _warn_placements(name: str, steps: list[Step], engaged: list[float]) -> None:
    for k, (s, e) in enumerate(zip(steps, engaged, strict=True)):
        if e < PLACEMENT_M:
            warnings.warn(
                f"{name}: step {k} ({s.part}) engages {e * 1e3:.2f} mm along its insertion path (under "
                f"{PLACEMENT_M * 1e3:g} mm): a placement, not an insertion",
                PlanWarning,
                stacklevel=5,  # the caller of plan_assembly
            )


def _gate_rows(gate: list) -> list[dict]:
    """The collision gate's report per part (:func:`planners.parts.load_parts`), as the summary records it."""
    return [
        {
            "part": g.part,
            "method": g.method,
            "threshold": g.threshold,
            "pieces": g.pieces,
            "cpu_seconds": round(g.seconds, 2),
            "min_gap_m": round(g.min_gap, 7),
            "volume_error": round(g.volume_error, 4),
            "tries": g.tries,
            "cached": g.cached,
            "note": g.note,
        }
        for g in gate
    ]


def step_engagement(parts: list[PartGeom], steps: list[Step], world: np.ndarray) -> list[float]:
    """How far (m) each step's part travels inside the holes of the parts already assembled, along its insertion
    path, on the exact meshes (:func:`mani_assembly.geometry.engagement.engaged_length_exact`); ``world``: the pose of
    the assembled CAD frame."""
    welded = {p.name: p.welded() for p in parts}

    def posed(name: str) -> tuple[np.ndarray, np.ndarray]:
        v, f = welded[name]
        return v @ world[:3, :3].T + world[:3, 3], f

    return [
        engaged_length_exact(posed(s.part), [posed(n) for n in sorted(s.into)], s.direction, s.length) for s in steps
    ]
