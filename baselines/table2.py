"""Table 2 (zero-shot transfer to the six assemblies) from ``mani-assembly evaluate --suite assemblies`` results.

    python baselines/table2.py runs/eval/table2_motion_tracking.json runs/eval/table2_global.json \
        runs/eval/table2_equiv.json runs/eval/table2_equiv_guided.json --out baselines/table2

Writes ``<out>.md``: per assembly the mean per-step success (the paper's "success rate per assembly step") with the
Wilson 95 % interval of the pooled episodes, the paper's number beside it, and the product of the per-step rates
(the whole-assembly success that independent steps would give); then every step's rate. ``<out>.json`` holds the
unchanged results documents and the paper's table.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from table1 import SEED_SUFFIX  # a sibling script: baselines/ is on the path when either runs

from mani_assembly.evaluation.results import assembly_summaries
from mani_assembly.protocol import ASSEMBLY_NAMES, SCRIPTED_POLICIES

# Table 2 of the paper: mean (+- std over steps) success per assembly step, zero-shot after training on FMB pegs
PAPER = {
    "motion_tracking": {
        "beams": 0.73,
        "stool": 0.68,
        "plumber_block": 0.77,
        "gamepad": 0.84,
        "toy_car": 0.68,
        "drone": 0.75,
    },
    "global": {"beams": 0.64, "stool": 0.50, "plumber_block": 0.45, "gamepad": 0.78, "toy_car": 0.42, "drone": 0.81},
    "equiv": {"beams": 0.75, "stool": 0.78, "plumber_block": 0.78, "gamepad": 0.89, "toy_car": 0.73, "drone": 0.87},
    "equiv_guided": {
        "beams": 0.93,
        "stool": 0.99,
        "plumber_block": 0.89,
        "gamepad": 0.92,
        "toy_car": 0.80,
        "drone": 0.86,
    },
}
LABELS = {
    "motion_tracking": "Motion Tracking",
    "blind_push": "Blind push (floor)",
    "random": "Random actions (floor)",
    "global": "Global",
    "equiv": "Equiv",
    "equiv_guided": "Equiv + Guided",
}


def label(doc: dict) -> str:
    """The row's name: the method, its joint preset where the results record one, and its episodes per step."""
    protocol = doc.get("protocol")
    preset = f", {protocol['preset']} joints" if isinstance(protocol, dict) else ""
    episodes = min(t["episodes"] for t in doc["tasks"].values())
    seed = _checkpoint(doc)[2]
    trained = f", seed {seed}" if seed else ""  # a training run's seed: its rows side by side
    return f"{LABELS.get(method(doc), method(doc))}{trained}{preset} ({episodes} ep.)"


def _checkpoint(doc: dict) -> tuple[str, str, str | None]:
    """The policy's kind, its checkpoint's name without a training run's ``_seed<k>`` suffix, and that seed."""
    kind, _, path = doc["policy"].partition(":")
    stem = Path(path).stem
    match = SEED_SUFFIX.match(stem)
    return kind, (match["variant"] if match else stem), (match["seed"] if match else None)


def method(doc: dict) -> str:
    """A scripted controller's name (``motion_tracking``, ``blind_push``, ``random``), or ``global``, ``equiv`` or
    ``equiv_guided`` (from the checkpoint name; a training run's ``<variant>_seed<k>`` is its variant)."""
    kind, stem, _ = _checkpoint(doc)
    return kind if kind in SCRIPTED_POLICIES else (stem if kind == "ppo" else f"hybrid_{stem}")


def protocol_text(doc: dict) -> str:
    """The header's description of the protocol: where the pose error goes, the horizon and how episodes end."""
    protocol = doc.get("protocol")
    noise = doc["pose_noise"]
    error = f"{noise['position_m'] * 1000:.0f} mm / {noise['rotation_deg']:.0f} deg"
    if not isinstance(protocol, dict):  # schema 1: the error was in the grasp, the protocol a sentence
        horizon = doc.get("horizon", "env limit")
        horizon = "100 (the env limit)" if horizon in (None, "env limit") else horizon
        return (
            f"in-hand error {error}, {{episodes}} episodes per step (seeds from 0), horizon {horizon} control steps, "
            f"{protocol or ''}"
        )
    ends = "episodes end at their first success" if protocol["until_success"] else "full-horizon episodes"
    return (
        f"pose error {error} ({protocol['noise_mode'].replace('_', '-')} reading), {{episodes}} episodes per step "
        f"(seeds from {protocol['seed_start']}), horizon {protocol['horizon']} control steps, "
        f"{protocol['reset_mode']} resets, {ends}"
    )


def tables(docs: list[dict], paper_columns: bool = True) -> str:
    """The markdown tables; ``paper_columns=False`` leaves the paper's numbers out (another protocol, e.g. no noise)."""
    names = [a for a in ASSEMBLY_NAMES if any(t.startswith(a + "/") for t in docs[0]["tasks"])]
    counts = sorted({min(t["episodes"] for t in d["tasks"].values()) for d in docs})
    episodes = f"{counts[0]}" if len(counts) == 1 else "/".join(str(c) for c in counts) + " (see each row)"
    robot = docs[0]["robot"]
    lines = [
        f"{'Zero-shot, ' if paper_columns else ''}{robot}, {protocol_text(docs[0]).format(episodes=episodes)}. "
        f"Cell: mean per-step success [Wilson 95 % of the pooled episodes]{' (paper)' if paper_columns else ''}; "
        "mean over assemblies: the mean of those cells, as the paper averages; mean over steps: every step weighted "
        "alike (the leaderboard's mean); product: the product of the per-step rates.",
        "",
        "| method | " + " | ".join(names) + " | mean over assemblies | mean over steps |",
        "|---" * (len(names) + 3) + "|",
    ]
    for doc in docs:
        summary = assembly_summaries(doc["tasks"])
        steps = [t for t in doc["tasks"] if t.partition("/")[0] in names]
        paper = PAPER.get(method(doc), {}) if paper_columns else {}
        cells = []
        for a in names:
            s = summary[a]
            ref = f" ({paper[a]:.2f})" if a in paper else ""
            cells.append(f"{s['mean_step_success']:.2f} [{s['ci95'][0]:.2f}, {s['ci95'][1]:.2f}]{ref}")
        mean = sum(summary[a]["mean_step_success"] for a in names) / len(names)
        shown = [paper[a] for a in names if a in paper]  # the paper's mean over the same columns as ours
        paper_mean = f" ({sum(shown) / len(shown):.2f})" if shown else ""
        step_mean = sum(doc["tasks"][t]["success_rate"] for t in steps) / len(steps)
        lines.append(f"| {label(doc)} | " + " | ".join(cells) + f" | {mean:.2f}{paper_mean} | {step_mean:.2f} |")
    lines += ["", "Product of the per-step rates (whole-assembly success if steps were independent):", ""]
    lines += ["| method | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for doc in docs:
        summary = assembly_summaries(doc["tasks"])
        lines.append(f"| {label(doc)} | " + " | ".join(f"{summary[a]['product_of_steps']:.2f}" for a in names) + " |")
    tasks = list(docs[0]["tasks"])
    lines += [
        "",
        "Per step (success [Wilson 95 %]):",
        "",
        "| step | " + " | ".join(label(d) for d in docs) + " |",
    ]
    lines.append("|---" * (len(docs) + 1) + "|")
    for t in tasks:
        cells = [
            f"{d['tasks'][t]['success_rate']:.2f} [{d['tasks'][t]['ci95'][0]:.2f}, {d['tasks'][t]['ci95'][1]:.2f}]"
            for d in docs
        ]
        lines.append(f"| {t} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", nargs="+", type=Path, help="results JSON files (suite assemblies or one assembly)")
    parser.add_argument("--out", type=Path, required=True, help="output path without suffix")
    parser.add_argument("--no-paper", action="store_true", help="leave out the paper's numbers (another protocol)")
    args = parser.parse_args()
    docs = [json.loads(p.read_text()) for p in args.results]
    if len({d["suite"] for d in docs}) != 1 or docs[0]["suite"] == "fmb":
        raise SystemExit("give results of one assembly suite (assemblies or one assembly), not fmb or a mix")
    markdown = tables(docs, paper_columns=not args.no_paper)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".md").write_text(markdown)
    args.out.with_suffix(".json").write_text(json.dumps({"paper": PAPER, "rows": docs}, indent=2) + "\n")
    print(markdown)
    print(f"wrote {args.out.with_suffix('.md')} and {args.out.with_suffix('.json')}")


if __name__ == "__main__":
    main()
