"""Re-run some tasks of a suite and put them into its results document: when a task changes (an assembly re-drawn
and re-planned), its cells are evaluated again under the document's own protocol and the rest is kept.

``python -m mani_assembly.evaluation.merge BASE.json UPDATE.json [UPDATE2.json ...] --out MERGED.json``

The update must be the same evaluation: the same policy and checkpoint, robot and every protocol field (preset,
noise reading and error, horizon, episodes, seeds, until-success, step success), and its tasks must be tasks of the
base. The merged document has the update's task entries, the suite's mean and bootstrap interval and the per-assembly
summaries computed again, and a ``merged`` list saying which tasks came from which command and when.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mani_assembly.evaluation.results import assembly_summaries, suite_mean
from mani_assembly.protocol import STEP_SUCCESS

__all__ = ["merge_results"]

SAME = ("policy", "robot", "checkpoint_sha256", "protocol", "pose_noise")
"""The fields a base and its update must share: together they are the evaluation's protocol."""


def merge_results(base: dict, update: dict) -> dict:
    """``base`` with the tasks of ``update`` in place of its own (a new document; neither input is changed). Raises
    ``ValueError`` naming the field where the two are not the same evaluation, or the tasks the base does not have."""
    for key in SAME:
        ours, theirs = _read(update, key), _read(base, key)
        if ours != theirs:
            raise ValueError(f"not the same evaluation: {key} is {ours!r} in the update, {theirs!r} in the base")
    unknown = sorted(set(update["tasks"]) - set(base["tasks"]))
    if unknown:
        raise ValueError(f"the update has tasks the base does not: {unknown}")
    tasks = {name: update["tasks"].get(name, row) for name, row in base["tasks"].items()}
    mean, interval = suite_mean(tasks)
    merged = {
        **base,
        "tasks": tasks,
        "mean_success": mean,
        "mean_ci95": interval,
        "merged": [
            *base.get("merged", []),
            {"tasks": list(update["tasks"]), "command": update.get("command"), "created": update.get("created")},
        ],
    }
    if "assemblies" in base:
        merged["assemblies"] = assembly_summaries(tasks)
    return merged


def _read(doc: dict, key: str):
    """A protocol field as it was evaluated: an assembly suite's document written before ``step_success`` was
    recorded ran the default."""
    value = doc.get(key)
    if key == "protocol" and doc.get("suite") != "fmb" and value is not None:
        return {"step_success": STEP_SUCCESS, **value}
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("base", type=Path, help="the suite's results document")
    parser.add_argument("updates", nargs="+", type=Path, help="results documents of some of its tasks, run again")
    parser.add_argument("--out", type=Path, required=True, help="where the merged document goes")
    args = parser.parse_args(argv)
    doc = json.loads(args.base.read_text())
    for path in args.updates:
        try:
            doc = merge_results(doc, json.loads(path.read_text()))
        except ValueError as err:
            parser.error(f"{path}: {err}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"{args.out}: mean {doc['mean_success']:.3f} over {len(doc['tasks'])} tasks")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
