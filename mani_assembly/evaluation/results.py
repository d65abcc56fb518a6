"""The results document ``mani-assembly evaluate`` writes and the leaderboard consumes (``schema_version`` 2).

Per task its success rate with a Wilson 95 % interval and every episode's outcome; for the suite the mean with a
paired bootstrap interval (the same seed gives every task the same draws); the protocol recorded in full, with the
package version and the checkpoint's SHA-256; for assembly suites, per assembly, the pooled success over its steps
and the product of the per-step rates (the whole-assembly success that independent steps would give). Also the seeds
a re-evaluation draws, so that no one can tune on them.
"""

from __future__ import annotations

from datetime import datetime, timezone

from mani_assembly.evaluation.stats import paired_bootstrap_mean, wilson_interval
from mani_assembly.hashing import file_sha256
from mani_assembly.protocol import POSE_NOISE, RESET_MODE

__all__ = [
    "RESULTS_SCHEMA_VERSION",
    "assembly_summaries",
    "format_row",
    "results_document",
    "suite_mean",
    "task_cells",
    "verification_seed_start",
]

RESULTS_SCHEMA_VERSION = 2


def verification_seed_start(checkpoint_sha256: str) -> int:
    """The first episode seed of a re-evaluation of a checkpoint: derived from its hash, at least 1e6, so far from
    the seeds ``0..99`` a submitter evaluates (and could tune) on, yet the same for everyone who re-runs it."""
    digest = str(checkpoint_sha256).strip().lower()
    if len(digest) < 12 or any(c not in "0123456789abcdef" for c in digest):
        raise ValueError(f"verification_seed_start: {checkpoint_sha256!r} is not a SHA-256 hex digest")
    return int(digest[:12], 16) % 1_000_000_000 + 1_000_000


def results_document(rows: list[dict], run: dict, protocol: dict, wall_time_s: float) -> dict:
    """The results document of a suite from its tasks' :func:`~mani_assembly.evaluation.runner.evaluate_task` rows.

    ``run``: ``suite``, ``policy``, ``robot`` and ``noise`` (the fraction of the protocol's pose error) as evaluated;
    ``protocol``: the rest of what the episodes were held to (preset, noise mode, episodes, seeds, ...), recorded
    beside the horizon read from the rows."""
    until_success = bool(protocol["until_success"])
    results = {row["task"]: _task_result(row, until_success) for row in rows}
    mean, interval = suite_mean(results)
    pose_noise = {key: value * run["noise"] for key, value in POSE_NOISE.items()}
    checkpoint = run["policy"].partition(":")[2] or None
    doc = {
        "schema_version": RESULTS_SCHEMA_VERSION,
        "suite": run["suite"],
        "policy": run["policy"],
        "robot": run["robot"],
        "protocol": {
            "robot": run["robot"],
            "preset": protocol["preset"],
            "noise_mode": protocol["noise_mode"],
            "pose_noise": pose_noise,
            "horizon": rows[0]["horizon"],
            "env_horizon_limit": rows[0]["env_horizon_limit"],
            "reset_mode": RESET_MODE,
            "episodes": protocol["episodes"],
            "seed_start": protocol["seed_start"],
            "until_success": until_success,
            **({"step_success": protocol["step_success"]} if "step_success" in protocol else {}),
        },
        "pose_noise": pose_noise,
        "package_version": _package_version(),
        "checkpoint_sha256": file_sha256(checkpoint) if checkpoint else None,
        "training_seed": _training_seed(checkpoint),
        "mean_success": mean,
        "mean_ci95": interval,
        "tasks": results,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "wall_time_s": round(wall_time_s, 1),
    }
    if run["suite"] != "fmb":
        doc["assemblies"] = assembly_summaries(results)
    return doc


def suite_mean(tasks: dict) -> tuple[float, list[float]]:
    """The suite's mean success over its tasks' entries and its paired-bootstrap 95 % interval."""
    _, low, high = paired_bootstrap_mean([r["outcomes"] for r in tasks.values()])
    return sum(r["success_rate"] for r in tasks.values()) / len(tasks), [low, high]


def _task_result(row: dict, until_success: bool) -> dict:
    """One task's entry of the results document, from its row."""
    rate = row["once"] / row["episodes"]
    return {
        "success_rate": rate,
        "episodes": row["episodes"],
        "successes": row["once"],
        "ci95": list(wilson_interval(row["once"], row["episodes"])),
        "success_once": rate,
        "success_at_end": None if until_success else row["at_end"] / row["episodes"],
        "outcomes": row["outcomes"],
        "wall_time_s": round(row["wall_s"], 1),
    }


def _package_version() -> str:
    import mani_assembly

    return str(mani_assembly.__version__)


def _training_seed(checkpoint: str | None) -> int | None:
    """The training seed in a checkpoint's config (``baselines/ppo.py``'s ``seed``), or None."""
    if not checkpoint:
        return None
    from mani_assembly.policies import load_policy

    seed = load_policy(checkpoint)[1].get("seed")
    return int(seed) if seed is not None else None


def assembly_summaries(tasks: dict) -> dict:
    """Per assembly: mean per-step success (Table 2's number), pooled success with its Wilson interval, and the
    product of the per-step rates (whole-assembly success if the steps were independent)."""
    out: dict[str, dict] = {}
    for name in dict.fromkeys(t.partition("/")[0] for t in tasks):
        rows = [r for t, r in tasks.items() if t.partition("/")[0] == name]
        wins, n = sum(r["successes"] for r in rows), sum(r["episodes"] for r in rows)
        product = 1.0
        for r in rows:
            product *= r["success_rate"]
        out[name] = {
            "steps": len(rows),
            "mean_step_success": sum(r["success_rate"] for r in rows) / len(rows),
            "pooled_success": wins / n,
            "ci95": list(wilson_interval(wins, n)),
            "product_of_steps": product,
        }
    return out


def task_cells(results: dict) -> list[str]:
    """Per task, in order: its success rate and Wilson interval as a table cell, ``0.95 [0.89, 0.98]``."""
    return [f"{t['success_rate']:.2f} [{t['ci95'][0]:.2f}, {t['ci95'][1]:.2f}]" for t in results["tasks"].values()]


def format_row(results: dict) -> str:
    """A Table-1-style markdown header and row: per-task success with its interval, and the mean."""
    names = list(results["tasks"])
    cells = task_cells(results)
    header = "| policy | " + " | ".join(names) + " | mean |"
    rule = "|---" * (len(names) + 2) + "|"
    row = f"| {results['policy']} ({results['robot']}) | " + " | ".join(cells) + f" | {results['mean_success']:.2f} |"
    return "\n".join([header, rule, row])
