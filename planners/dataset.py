"""``mani-assembly dataset build``: a dataset of planned assemblies, seeded variants of the six families.

mani-assembly dataset build --families all --per-family 10 --out DIR [--seed 0] [--backend ray]
mani-assembly dataset card DIR            # rewrite DIR/index.json and DIR/README.md from the per-assembly rows

Each variant is one draw of its family's ``Params`` (``mani_assembly.cad.assemblies.<family>.Params.sample``) from
the stream ``(seed, family, index)``, so an assembly's id names it for good: ``stool_004`` of seed 0 is the same CAD
on every machine, whichever other variants are built beside it. A variant goes through four gates, and the first one
it fails is its outcome in the index:

1. ``cad``: the CAD gate (exact pieces, no overlap, every joint keeps its clearance), writing ``<id>/cad/``;
2. ``plan``: the planner (sequence, grasps, dual-arm IK, RRT-connect, fixtures) writing ``<id>/plan.json``;
3. ``plan_check``: the plan re-verified from its files (``mani-assembly plan check``);
4. ``tracking``: every step as ``AssemblyStep-v1``, zero error, the motion tracker (the planner's task check, one
   seed a step, without the whole rollout), ``<id>/task_check.json``.

A variant that passes all four is ``planned``. A failed variant keeps only its row: its folder is removed. Rows are
written one file per variant (``DIR/.rows/<id>.json``) as they finish, so a build that is stopped and started again
plans only the rest; the index and the card are written from the rows at the end. One fresh process per variant, as
for ``plan --all`` (OMPL's RNG is seeded once per process).

Every plan folder reads through the one plan reader (``mani_assembly.plans.load_plan``) and runs as
``AssemblyStep-v1(plan=DIR/<id>, step=k)`` or ``Assembly-v1(plan=DIR/<id>)``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from mani_assembly.plans.dataset import DATASET_SCHEMA_VERSION, INDEX_FILE, load_index, planned_rows

ROWS_DIR = ".rows"
CARD_FILE = "README.md"
HISTOGRAM_FILE = "histograms.png"
TEST_EVERY = 5
"""Every fifth planned variant of a family (in index order: the 5th, the 10th, ...) is held out: the ``test`` split,
the ``generated`` suite. Counted over the planned ones, so that every family of a release has test assemblies."""
GATES = ("cad", "plan", "plan_check", "tracking")


def family_names(families: str) -> tuple[str, ...]:
    """``all`` or a comma-separated list of the six family names."""
    from mani_assembly.cad.assemblies import ASSEMBLY_NAMES

    names = ASSEMBLY_NAMES if families == "all" else tuple(f.strip() for f in families.split(",") if f.strip())
    unknown = [f for f in names if f not in ASSEMBLY_NAMES]
    if unknown or not names:
        raise ValueError(f"families {unknown or families!r}: give all or some of {', '.join(ASSEMBLY_NAMES)}")
    return names


def variant_id(family: str, index: int) -> str:
    return f"{family}_{index:03d}"


def variant_params(family: str, index: int, seed: int) -> Any:
    """The ``Params`` of variant ``index`` of ``family``: its own random stream, independent of the others."""
    from mani_assembly.cad.assemblies import ASSEMBLY_NAMES, sample_params

    return sample_params(family, np.random.default_rng([seed, ASSEMBLY_NAMES.index(family), index]))


def build_variant(job: dict) -> dict:
    """Build, plan and check one variant (``job``: family, index, seed, out); returns its index row.

    Runs in a worker process of its own; every failure of a gate becomes the row's outcome, nothing is raised.
    """
    from mani_assembly.cad.assemblies import get_assembly, write_assembly_assets
    from mani_assembly.geometry.errors import GeometryError

    family, index, out = job["family"], job["index"], Path(job["out"])
    params = variant_params(family, index, job["seed"])
    vid = variant_id(family, index)
    folder = out / vid
    row: dict[str, Any] = {
        "id": vid,
        "family": family,
        "index": index,
        "split": None,  # set over the family's planned variants by write_index
        "parameters": dataclasses.asdict(params),
        "outcome": None,
        "gate": None,
        "cpu_seconds": {},
    }
    spec = get_assembly(family, params, vid)
    row["parts"] = len(spec.parts)
    cpu = time.process_time()
    shutil.rmtree(folder, ignore_errors=True)
    try:
        write_assembly_assets(
            spec,
            folder / "cad",
            clearance_m=round(params.clearance * 1e-3, 9),
            lead_in=False,
            preview=False,
            extra={"family": family, "parameters": row["parameters"], "dataset_seed": job["seed"]},
        )
    except GeometryError as exc:
        return _failed(row, folder, "cad", exc)
    finally:
        row["cpu_seconds"]["cad"] = round(time.process_time() - cpu, 1)
    for gate, run in (("plan", _plan), ("plan_check", _plan_check), ("tracking", _tracking)):
        cpu = time.process_time()
        try:
            row.update(run(folder, out, vid))
        except Exception as exc:  # noqa: BLE001 (any failure of a gate is that variant's outcome, and the sweep goes on)
            return _failed(row, folder, gate, exc)
        finally:  # a failed gate's cost counts too: it is part of what a release costs
            row["cpu_seconds"][gate] = round(time.process_time() - cpu, 1)
    row["outcome"] = "planned"
    return row


def _failed(row: dict, folder: Path, gate: str, exc: BaseException) -> dict:
    shutil.rmtree(folder, ignore_errors=True)
    message = " ".join(str(exc).split())
    row.update(gate=gate, outcome=f"{gate}: {type(exc).__name__}: {message[:400]}")
    return row


def _plan(folder: Path, out: Path, vid: str) -> dict:
    from planners.pipeline import plan_assembly

    summary = plan_assembly(
        folder / "cad" / "parts", folder, name=vid, progress=False, workcell=out / "workcell.json", reference=False
    )
    steps = summary.get("steps") or []
    return {
        "steps": len(steps),
        "sequence": summary["sequence"],
        "placements": [s["part"] for s in steps if s["kind"] != "insertion"],
        "planning_cpu_seconds": summary["cpu_seconds"]["total"],
    }


def _plan_check(folder: Path, out: Path, vid: str) -> dict:
    from planners.check import check_plan

    return {"plan_check": dict(check_plan(folder).checks)}


def _tracking(folder: Path, out: Path, vid: str) -> dict:
    from mani_assembly.evaluation.task_check import RESULT_FILE, run_task_check

    doc = run_task_check(folder, seeds=1, rollout=False, progress=False, write=False)
    doc["plan"] = "plan.json"  # relative to the plan folder, so that the release can move
    (folder / RESULT_FILE).write_text(json.dumps(doc, indent=1) + "\n")
    failed = [s for s in doc["steps"] if s["failure"] is not None]
    if failed:
        raise RuntimeError("; ".join(f"step {s['step']} ({s['moving']}): {s['failure']}" for s in failed))
    return {"tracked_steps": len(doc["steps"])}


# ------------------------------------------------------------------------------------------------ index and card


def write_index(out: Path, rows: list[dict], meta: dict) -> dict:
    """``index.json``: the build's settings and one row per variant, in id order (a list under ``assemblies``), each
    planned one with its split (:data:`TEST_EVERY`)."""
    from mani_assembly.distributed import write_json_atomic

    rows = sorted(rows, key=lambda r: r["id"])
    position: Counter[str] = Counter()
    for row in rows:
        if row["outcome"] != "planned":
            row["split"] = None
            continue
        position[row["family"]] += 1
        row["split"] = "test" if position[row["family"]] % TEST_EVERY == 0 else "train"
    doc = {"schema_version": DATASET_SCHEMA_VERSION, **meta, "assemblies": rows}
    write_json_atomic(out / INDEX_FILE, doc)
    return doc


def write_card(out: Path, doc: dict) -> str:
    """The dataset card (``README.md``) and its histograms: counts, parts and steps, planning cost, failures."""
    rows = doc["assemblies"]
    ok = planned_rows(doc)
    families = sorted({r["family"] for r in rows}, key=[r["family"] for r in rows].index)
    lines = [
        f"# {doc['release']}: {len(ok)} planned assemblies of {len(families)} families",
        "",
        "Built with "
        + ", then ".join(f"`{c}`" for c in doc["commands"])
        + f" (dataset seed {doc['seed']}, mani-assembly {doc['version']}). Each variant is "
        "a seeded draw of its family's parameters; it is `planned` when it passed the CAD gate, the planner, "
        "`plan check` and zero-error motion tracking of every step (`planners/dataset.py`). Every fifth planned "
        "variant of a family is held out (`test`): the `generated` evaluation suite.",
        "",
        "| family | tried | planned | train | test | parts | steps | planning CPU s (median, max) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    lines += [_family_row(fam, [r for r in rows if r["family"] == fam]) for fam in families]
    lines += _cost_section(rows, ok) + _failures_section(rows) + _placements_section(ok)
    text = "\n".join(lines) + "\n"
    (out / CARD_FILE).write_text(text)
    _histograms(out / HISTOGRAM_FILE, ok)
    return text


def _family_row(family: str, rows: list[dict]) -> str:
    """The card's table row of one family, from its rows."""
    good = [r for r in rows if r["outcome"] == "planned"]
    cpu = [r["planning_cpu_seconds"] for r in good]
    parts = sorted({r["parts"] for r in good})
    steps = sorted({r["steps"] for r in good})
    return (
        f"| {family} | {len(rows)} | {len(good)} | {sum(r['split'] == 'train' for r in good)} | "
        f"{sum(r['split'] == 'test' for r in good)} | {_span(parts)} | {_span(steps)} | "
        + (f"{np.median(cpu):.1f}, {max(cpu):.1f} |" if cpu else "- |")
    )


def _cost_section(rows: list[dict], ok: list[dict]) -> list[str]:
    """The histograms and the card's ``Cost``: planning the planned variants, and everything the build spent."""
    cpu_all = [r["planning_cpu_seconds"] for r in ok]
    total = [sum(r["cpu_seconds"].values()) for r in rows]
    return [
        "",
        f"![Parts, steps and planning CPU seconds of the planned assemblies]({HISTOGRAM_FILE})",
        "",
        "## Cost",
        "",
        f"- Planning: {sum(cpu_all):.0f} CPU s for the {len(ok)} planned ones (median {np.median(cpu_all):.1f} "
        f"per plan)."
        if cpu_all
        else "- Planning: nothing planned.",
        f"- Everything, all four gates and the failed variants included: {sum(total):.0f} CPU s, "
        f"{sum(total) / max(1, len(ok)):.1f} CPU s per planned assembly. A release of N assemblies costs about N times "
        "that, divided by the cores the build runs on (`--backend ray --address ...` spreads it over a cluster).",
    ]


def _failures_section(rows: list[dict]) -> list[str]:
    """The card's ``Failures by gate``: how many variants each gate stopped, and why each one."""
    lines = ["", "## Failures by gate", ""]
    failures = Counter(r["gate"] for r in rows if r["outcome"] != "planned")
    if not failures:
        lines.append("None: every variant tried is planned.")
    for gate in GATES:
        if failures.get(gate):
            lines.append(f"- `{gate}`: {failures[gate]}")
            lines += [f"  - {r['id']}: {r['outcome'][:240]}" for r in rows if r["gate"] == gate]
    return lines


def _placements_section(ok: list[dict]) -> list[str]:
    """The card's ``Steps that are placements`` (none: no section)."""
    placements = [(r["id"], p) for r in ok for p in r.get("placements", [])]
    if not placements:
        return []
    return [
        "",
        "## Steps that are placements",
        "",
        "Engaged under 2 mm along their path (the planner's summary): "
        + ", ".join(f"{vid} {part}" for vid, part in placements)
        + ".",
    ]


def _span(values: list[int]) -> str:
    return "-" if not values else str(values[0]) if len(values) == 1 else f"{values[0]}-{values[-1]}"


def _histograms(path: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(10, 2.8), dpi=80)
    for ax, key, label in zip(
        axes, ("parts", "steps", "planning_cpu_seconds"), ("parts", "insertion steps", "planning CPU s"), strict=True
    ):
        values = [r[key] for r in rows]
        if values and key != "planning_cpu_seconds":
            ax.hist(values, bins=np.arange(min(values) - 0.5, max(values) + 1.5), rwidth=0.8)
        elif values:
            ax.hist(values, bins=12)
        ax.set_xlabel(label)
        ax.set_ylabel("assemblies")
    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


# ------------------------------------------------------------------------------------------------------ commands


def build(
    out: Path,
    families: tuple[str, ...],
    per_family: int,
    seed: int = 0,
    backend: str = "local",
    address: str | None = None,
    workers: int = 2,
    quiet: bool = False,
    command: str = "",
) -> dict:
    """Build (or finish building) the dataset in ``out``; returns its index document."""
    from mani_assembly import __version__
    from mani_assembly.distributed import map_jobs
    from mani_assembly.paths import tasks_dir

    if per_family < 1:
        raise ValueError(f"--per-family must be >= 1, got {per_family}")
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    workcell = out / "workcell.json"
    if not workcell.is_file():  # the dataset carries its workcell: its plans name it, and it moves with them
        shutil.copyfile(tasks_dir() / "workcell.json", workcell)
    earlier = load_index(out) if (out / INDEX_FILE).is_file() else {"commands": [], "assemblies": []}
    _seed_rows(out, earlier["assemblies"])
    jobs = [{"family": f, "index": i, "seed": seed, "out": str(out)} for f in families for i in range(per_family)]
    rows = map_jobs(
        build_variant,
        jobs,
        backend=backend,
        address=address,
        workers=workers,
        result_paths=[out / ROWS_DIR / f"{variant_id(j['family'], j['index'])}.json" for j in jobs],
        desc="dataset build",
        quiet=quiet,
        fresh_process=True,
    )
    runs = [*earlier["commands"], command or "mani-assembly dataset build"]
    meta = {"release": out.name, "seed": seed, "version": __version__, "commands": runs}
    doc = write_index(out, _all_rows(out, earlier["assemblies"], rows), meta)
    write_card(out, doc)
    return doc


def _all_rows(out: Path, index_rows: list[dict], rows: list[dict]) -> list[dict]:
    """Every row of the folder: its index's (``index_rows``), the per-variant files' and this build's (a release
    built in several runs; a shipped release has only its index, ``.rows`` is not committed)."""
    by_id = {r["id"]: r for r in index_rows}
    by_id.update((r["id"], r) for r in (json.loads(p.read_text()) for p in (out / ROWS_DIR).glob("*.json")))
    by_id.update((r["id"], r) for r in rows)
    return list(by_id.values())


def _seed_rows(out: Path, index_rows: list[dict]) -> None:
    """Write the index's rows as per-variant files where there are none, so that a build over a folder that has only
    its index (a shipped release) skips what the index already has."""
    from mani_assembly.distributed import write_json_atomic

    for row in index_rows:
        path = out / ROWS_DIR / f"{row['id']}.json"
        if not path.is_file():
            write_json_atomic(path, row)


def _parser() -> argparse.ArgumentParser:
    from mani_assembly.distributed import add_backend_arguments

    p = argparse.ArgumentParser(
        prog="mani-assembly dataset", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="sample, plan and check variants of the six families into a dataset folder")
    b.add_argument("--families", default="all", help="all, or a comma-separated list of family names")
    b.add_argument("--per-family", type=int, default=10, help="variants tried per family (default 10)")
    b.add_argument("--out", required=True, help="the dataset folder")
    b.add_argument("--seed", type=int, default=0, help="the dataset seed: variant k of a family is fixed by it")
    b.add_argument("--workers", type=int, default=2, help="processes (local) or CPUs (a local Ray)")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    add_backend_arguments(b)
    c = sub.add_parser("card", help="rewrite the index and the card from the rows already built")
    c.add_argument("folder")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    if args.command == "card":
        folder = Path(args.folder)
        old = load_index(folder)
        meta = {k: old[k] for k in ("release", "seed", "version", "commands")}
        write_card(folder, write_index(folder, _all_rows(folder, old["assemblies"], []), meta))
        return 0
    try:
        doc = build(
            Path(args.out),
            family_names(args.families),
            args.per_family,
            seed=args.seed,
            backend=args.backend,
            address=args.address,
            workers=args.workers,
            quiet=args.quiet,
            command="mani-assembly dataset " + " ".join(argv),
        )
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    ok = planned_rows(doc)
    print(f"{len(ok)} of {len(doc['assemblies'])} variants planned; index {Path(args.out) / INDEX_FILE}")
    for reason, n in Counter(r["gate"] for r in doc["assemblies"] if r["outcome"] != "planned").items():
        print(f"  failed at {reason}: {n}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
