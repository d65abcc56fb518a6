"""Table 1 from ``mani-assembly evaluate`` results: one row per policy variant and protocol, in markdown and JSON.

    python baselines/table1.py runs/eval/mt.json runs/eval/ppo_equiv_guided_seed*.json ... \
        --out baselines/checkpoints/paper_protocol/table1

Rows are grouped by (policy variant, preset, noise mode, robot). A variant is ``motion_tracking``, the checkpoint's
name for ``ppo:`` (``global``, ``equiv``, ``equiv_guided``) or ``hybrid:<name>``, with a ``_seed<k>`` suffix of the
checkpoint's name taken as its training seed (else the results' ``training_seed``). A row of one results file shows
per-task success with its Wilson 95 % interval; a row of several training seeds (evaluated alike) shows per task the
mean over seeds and its min-max, and its mean with the std and min-max across seeds. Every row has the paired
bootstrap 95 % interval of its mean over the episodes (paired across tasks and seeds: the same episode seeds); it is
the evaluation's uncertainty, the spread across seeds is the training's. The paper's means are shown only on rows
evaluated under the physical (in_hand) error on the floating gripper we train on (Table 1 is same-domain). Results
of ``schema_version`` 1 (no protocol, no outcomes) are read as ``hard`` preset, ``in_hand`` noise, without a
bootstrap interval.

Writes ``<out>.md`` and ``<out>.json`` (``{"suite", "rows": [row, ...]}``, each row with its numbers and the unchanged
results documents it was built from).
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

from mani_assembly.evaluation.results import task_cells
from mani_assembly.evaluation.stats import paired_bootstrap_mean, seed_spread
from mani_assembly.protocol import DEFAULT_NOISE_MODE, FLOOR_POLICIES, SCRIPTED_POLICIES, is_ranked

PAPER_MEANS = {"motion_tracking": 0.64, "global": 0.71, "equiv": 0.78, "equiv_guided": 0.89}
PAPER_NOISE_MODE = DEFAULT_NOISE_MODE  # the paper's error is physical: "noise to the pose of the object to be inserted"
# the paper's Table 1 is same-domain: evaluated on the embodiment it trains on; it has no per-arm Table 1 numbers
PAPER_ROBOT = "floating_panda_gripper"
SEED_SUFFIX = re.compile(r"^(?P<variant>.+?)_seed(?P<seed>\d+)$")
# protocol fields that must agree between the training seeds averaged in one row
SAME_PROTOCOL = ("horizon", "episodes", "seed_start", "pose_noise", "until_success", "reset_mode")


def variant_and_seed(doc: dict) -> tuple[str, int | None]:
    """The policy variant of a results document and its training seed (None if unknown or not trained)."""
    kind, _, path = doc["policy"].partition(":")
    if kind in SCRIPTED_POLICIES:
        return kind, None
    stem = Path(path).stem
    match = SEED_SUFFIX.match(stem)
    name, seed = (match["variant"], int(match["seed"])) if match else (stem, None)
    if seed is None and doc.get("training_seed") is not None:
        seed = int(doc["training_seed"])
    return (f"hybrid:{name}" if kind == "hybrid" else name), seed


def protocol(doc: dict) -> dict:
    """The evaluation protocol of a results document (schema 1: the in-hand error on the hard preset)."""
    if isinstance(doc.get("protocol"), dict):
        return doc["protocol"]
    return {"robot": doc["robot"], "preset": "hard", "noise_mode": "in_hand", "pose_noise": doc.get("pose_noise")}


def paper_row(doc: dict) -> str | None:
    """The paper's Table 1 row this result corresponds to (``motion_tracking``, ``global``, ``equiv`` or
    ``equiv_guided``); None for the hybrid, which has no paper row."""
    variant, _ = variant_and_seed(doc)
    return None if variant.startswith("hybrid:") or variant in FLOOR_POLICIES else variant


def group_rows(docs: list[dict], names: list[str] | None = None) -> list[dict]:
    """Rows of Table 1, in order of first appearance: one per (variant, preset, noise mode, robot)."""
    names = names or [doc["policy"] for doc in docs]
    groups: dict[tuple, list[tuple[str, dict]]] = {}
    for name, doc in zip(names, docs):
        variant, _ = variant_and_seed(doc)
        proto = protocol(doc)
        groups.setdefault((variant, proto["preset"], proto["noise_mode"], doc["robot"]), []).append((name, doc))
    return [_row(key, members) for key, members in groups.items()]


def _row(key: tuple, members: list[tuple[str, dict]]) -> dict:
    variant, preset, noise_mode, robot = key
    docs = [doc for _, doc in members]
    seeds = [variant_and_seed(doc)[1] for doc in docs]
    label = f"{variant} / {preset} / {noise_mode} / {robot}"
    if len(docs) > 1:
        if None in seeds or len(set(seeds)) != len(seeds):
            raise SystemExit(
                f"{label}: {len(docs)} results files without distinct training seeds {seeds} "
                f"({', '.join(name for name, _ in members)}): name checkpoints <variant>_seed<k>.pt or give "
                "training_seed, one file per seed"
            )
        first = protocol(docs[0])
        for name, doc in members[1:]:
            differ = [f for f in SAME_PROTOCOL if protocol(doc).get(f) != first.get(f)]
            if differ or list(doc["tasks"]) != list(docs[0]["tasks"]):
                raise SystemExit(
                    f"{label}: {name} was not evaluated like {members[0][0]} "
                    f"(differs in {', '.join(differ) or 'tasks'}): seeds are averaged over the same protocol only"
                )
    tasks = list(docs[0]["tasks"])
    per_task = {}
    for task in tasks:
        rates = [doc["tasks"][task]["success_rate"] for doc in docs]
        per_task[task] = {"mean": sum(rates) / len(rates), "min": min(rates), "max": max(rates)}
    outcomes = [doc["tasks"][t].get("outcomes") for doc in docs for t in tasks]
    ci95 = None
    if all(o is not None for o in outcomes):
        _, low, high = paired_bootstrap_mean(outcomes)
        ci95 = [low, high]
    spread = seed_spread([doc["mean_success"] for doc in docs])
    paper = PAPER_MEANS.get(paper_row(docs[0])) if (noise_mode, robot) == (PAPER_NOISE_MODE, PAPER_ROBOT) else None
    return {
        "variant": variant,
        "preset": preset,
        "noise_mode": noise_mode,
        "robot": robot,
        "training_seeds": seeds,
        "n_files": len(docs),
        "episodes": min(t["episodes"] for doc in docs for t in doc["tasks"].values()),
        "mean_success": spread["mean"],
        "seed_spread": spread if len(docs) > 1 else None,
        "ci95_paired_bootstrap": ci95,
        "tasks": per_task,
        "paper_mean": paper,
        "files": [name for name, _ in members],
        "results": docs,
    }


def _cells(row: dict) -> list[str]:
    if row["n_files"] == 1:
        return task_cells(row["results"][0])
    return [f"{t['mean']:.2f} ({t['min']:.2f}-{t['max']:.2f})" for t in row["tasks"].values()]


def _mean_cell(row: dict) -> str:
    spread = row["seed_spread"]
    if spread is None:
        return f"{row['mean_success']:.2f}"
    return f"{spread['mean']:.2f} ± {spread['std']:.2f} ({spread['min']:.2f}-{spread['max']:.2f}, {spread['n']} seeds)"


def blind_push_floor(rows: list[dict], row: dict) -> float | None:
    """The blind push's mean under ``row``'s protocol (preset, noise reading, robot), if it is among ``rows``."""
    for other in rows:
        if other["variant"] == "blind_push" and all(other[k] == row[k] for k in ("preset", "noise_mode", "robot")):
            return other["mean_success"]
    return None


def table(rows: list[dict]) -> str:
    names = list(rows[0]["tasks"])
    header = ["policy", "preset", "noise", *names, "mean", "95 % CI (paired bootstrap)", "blind push", "paper's mean"]
    lines = ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    for row in rows:
        first = row["training_seeds"][0]
        if row["n_files"] > 1:
            seeds = f", seeds {', '.join(str(s) for s in row['training_seeds'])}"
        else:  # one run: name its seed, if it has one, so a chosen seed is never an anonymous row
            seeds = "" if first is None else f", seed {first}"
        ci = row["ci95_paired_bootstrap"]
        floor = blind_push_floor(rows, row)
        kind = " (floor)" if row["variant"] in FLOOR_POLICIES else ""
        cells = [
            f"{row['variant']}{kind} ({row['robot']}, {row['episodes']} ep.{seeds})",
            row["preset"],
            row["noise_mode"] + ("" if is_ranked(row["noise_mode"]) else " (unranked)"),
            *_cells(row),
            _mean_cell(row),
            f"[{ci[0]:.2f}, {ci[1]:.2f}]" if ci else "",
            f"{floor:.2f}" if floor is not None else "not run",
            f"{row['paper_mean']:.2f}" if row["paper_mean"] is not None else "",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "Single-file rows: per-task success with its Wilson 95 % interval. Multi-seed rows: per task the mean over "
        "training seeds (min-max); the mean ± std (min-max) across seeds. The paired bootstrap interval resamples "
        "episode seeds jointly over tasks (and seeds): the evaluation's uncertainty, not the training's.",
        "The blind push column is the floor of the row's own protocol (preset, noise reading, robot): a controller "
        "that reads no observation and pushes 1 cm a step along the axis. A reading whose floor scores near the "
        "methods measures nothing: the observation reading (unranked) is one.",
        "The paper's means are shown only for rows under the physical (in_hand) error on the training embodiment (the "
        "floating gripper), the paper's Table 1 protocol as we read it; the paper's clearance and chamfer are unknown, "
        "so no preset matches it exactly.",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", nargs="+", type=Path, help="results JSON files from mani-assembly evaluate")
    parser.add_argument("--out", type=Path, required=True, help="output path without suffix")
    args = parser.parse_args(argv)
    docs = [json.loads(p.read_text()) for p in args.results]
    suites = {d["suite"] for d in docs}
    if len(suites) != 1:
        raise SystemExit(f"results mix suites {sorted(suites)}: one table per suite")
    tasks = {tuple(d["tasks"]) for d in docs}
    if len(tasks) != 1:
        raise SystemExit(f"results cover different tasks {sorted(tasks)}: one table per task set")
    rows = group_rows(docs, [str(p) for p in args.results])
    markdown = table(rows)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".md").write_text(markdown)
    args.out.with_suffix(".json").write_text(json.dumps({"suite": suites.pop(), "rows": rows}, indent=2) + "\n")
    print(markdown)
    print(f"wrote {args.out.with_suffix('.md')} and {args.out.with_suffix('.json')}")


if __name__ == "__main__":
    main()
