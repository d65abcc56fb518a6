"""Table 1 from ``mani-assembly evaluate`` results: one row per results file, in markdown and as one JSON document.

    python baselines/table1.py runs/eval/mt_floating.json runs/eval/ppo_global_floating.json ... \
        --out baselines/checkpoints/table1

Writes ``<out>.md`` (per-task success with its Wilson 95 % interval, the mean, the paper's means for reference) and
``<out>.json`` (``{"rows": [results, ...]}``, each row the unchanged results document).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mani_assembly.evaluation.evaluate import task_cells

PAPER_MEANS = {"motion_tracking": 0.64, "global": 0.71, "equiv": 0.78, "equiv_guided": 0.89}


def paper_row(doc: dict) -> str | None:
    """The paper's Table 1 row this result corresponds to (``motion_tracking``, ``global``, ``equiv`` or
    ``equiv_guided``, from the policy kind or the checkpoint's name); None for the hybrid, which has no paper row."""
    kind, _, path = doc["policy"].partition(":")
    if kind == "hybrid":
        return None
    return kind if kind == "motion_tracking" else Path(path).stem


def table(docs: list[dict]) -> str:
    names = list(docs[0]["tasks"])
    lines = ["| policy | " + " | ".join(names) + " | mean | paper's mean |", "|---" * (len(names) + 3) + "|"]
    for doc in docs:
        episodes = min(t["episodes"] for t in doc["tasks"].values())
        paper = PAPER_MEANS.get(paper_row(doc))
        cells = [f"{doc['policy']} ({doc['robot']}, {episodes} ep.)", *task_cells(doc), f"{doc['mean_success']:.2f}"]
        lines.append("| " + " | ".join(cells) + (f" | {paper:.2f} |" if paper is not None else " | |"))
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", nargs="+", type=Path, help="results JSON files from mani-assembly evaluate")
    parser.add_argument("--out", type=Path, required=True, help="output path without suffix")
    args = parser.parse_args()
    docs = [json.loads(p.read_text()) for p in args.results]
    suites = {d["suite"] for d in docs}
    if len(suites) != 1:
        raise SystemExit(f"results mix suites {sorted(suites)}: one table per suite")
    markdown = table(docs)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".md").write_text(markdown)
    args.out.with_suffix(".json").write_text(json.dumps({"suite": suites.pop(), "rows": docs}, indent=2) + "\n")
    print(markdown)
    print(f"wrote {args.out.with_suffix('.md')} and {args.out.with_suffix('.json')}")


if __name__ == "__main__":
    main()
