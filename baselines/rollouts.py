"""The whole-assembly table: continuous ``Assembly-v1`` rollouts beside the product of ``AssemblyStep-v1`` rates.

    python baselines/rollouts.py runs/rollouts/*.json --steps mt0=runs/eval/step_mt_panda_zero.json \
        --steps mt1=runs/eval/table2_motion_tracking.json --steps eg1=runs/eval/table2_equiv_guided.json \
        --out baselines/rollouts

Each rollout results file (``mani-assembly rollout --out``) gives one row: whole-assembly success with its Wilson
interval, and per step the success among the rollouts that reached it. The JSON names the ``best_controller`` under
the default protocol (most whole assemblies, then most parts seated; floors excluded). ``--steps KEY=FILE`` names step
results (``mani-assembly evaluate --out``, ``--step-success seat`` for the rollout's own success) whose per-assembly
product of step rates is printed beside the rows of the same checkpoint (its file stem, noise and joints:
``equiv_guided_seat1``) or else controller kind and noise (``mt0``: motion tracking at zero noise, ``mt1`` / ``eg1``
/ ``bp1`` / ``rnd1``: motion tracking / the Equiv+Guided policy / the blind push / random actions at the default noise;
``-paper`` appended for rollouts on the bevelled joints), with their robot, since the step tasks' protocol is not the
rollout's. The two floors (``blind_push``, ``random``) are marked as such.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mani_assembly.protocol import DEFAULT_NOISE_MODE, FLOOR_POLICIES

KEY_OF_CONTROLLER = {"motion_tracking": "mt", "blind_push": "bp", "random": "rnd"}


def _key(doc: dict) -> str:
    """The ``--steps`` key of a rollout: controller kind and noise, ``-paper`` on bevelled joints (``mt1-paper``)."""
    kind = KEY_OF_CONTROLLER.get(doc["controller"], "eg" if "equiv_guided" in doc["controller"] else "x")
    joints = "" if _preset(doc) == "plan" else f"-{_preset(doc)}"
    return f"{kind}{doc['protocol']['noise_fraction']:g}{joints}"


def _checkpoint_key(doc: dict) -> str | None:
    """A checkpoint rollout's own ``--steps`` key: the checkpoint's file stem, noise and joints
    (``equiv_guided_seat1``), looked up before the kind's (``eg1``), so two policies of one kind get their own."""
    _, _, path = doc["controller"].partition(":")
    if not path:
        return None
    joints = "" if _preset(doc) == "plan" else f"-{_preset(doc)}"
    return f"{Path(path).stem}{doc['protocol']['noise_fraction']:g}{joints}"


def _preset(doc: dict) -> str:
    """The rollout's joint geometry; results written before ``Assembly-v1`` had ``preset`` are the plan's."""
    return doc["protocol"].get("preset", "plan")


def _noise_mode(doc: dict) -> str:
    """The rollout's noise reading; results written before ``Assembly-v1`` had ``noise_mode`` are the in-hand one."""
    return doc["protocol"].get("noise_mode", "in_hand")


def _steps_product(doc: dict, assembly: str) -> tuple[float | None, str]:
    summary = doc.get("assemblies", {}).get(assembly)
    if summary is None:
        return None, ""
    n = min(t["episodes"] for name, t in doc["tasks"].items() if name.startswith(f"{assembly}/"))
    seat = ", to the seat" if doc.get("protocol", {}).get("step_success") == "seat" else ""
    return summary["product_of_steps"], f"{doc['robot']}, {n} ep/step{seat}"


def build(rollouts: list[dict], steps: dict[str, dict]) -> tuple[list[dict], str]:
    rows = []
    for doc in sorted(
        rollouts,
        key=lambda d: (d["assembly"], d["controller"], d["protocol"]["noise_fraction"], _noise_mode(d), _preset(d)),
    ):
        s = doc["summary"]
        key = next((k for k in (_checkpoint_key(doc), _key(doc)) if k in steps), None)
        product, source = _steps_product(steps[key], doc["assembly"]) if key is not None else (None, "")
        rows.append(
            {
                "assembly": doc["assembly"],
                "controller": doc["controller"],
                "noise_fraction": doc["protocol"]["noise_fraction"],
                "noise_mode": _noise_mode(doc),
                "preset": _preset(doc),
                "episodes": s["episodes"],
                "whole_success": s["whole_success"],
                "whole_rate": s["whole_rate"],
                "whole_wilson95": s["whole_wilson95"],
                "steps": [
                    {k: st[k] for k in ("moving", "reached", "success", "rate", "failures")} for st in s["steps"]
                ],
                "product_of_rollout_step_rates": s["product_of_step_rates"],
                "assembly_step_product": product,
                "assembly_step_source": source,
                "median_sim_time_s": s["median_sim_time_s"],
                "median_wall_s": s["median_wall_s"],
            }
        )
    lines = [
        "| assembly | controller | noise | noise mode | joints | whole assembly (Wilson 95 %) | per step (successes / "
        "reached) | product of AssemblyStep-v1 rates | sim s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lo, hi = r["whole_wilson95"]
        per_step = " ".join(f"{st['success']}/{st['reached']}" for st in r["steps"])
        product = (
            ""
            if r["assembly_step_product"] is None
            else f"{r['assembly_step_product']:.2g} ({r['assembly_step_source']})"
        )
        controller = r["controller"].replace("baselines/checkpoints/", "").replace("ppo:", "").replace(".pt", "")
        controller += " (floor)" if r["controller"] in FLOOR_POLICIES else ""
        lines.append(
            f"| {r['assembly']} | {controller} | {r['noise_fraction']:g} | {r['noise_mode']} | {r['preset']} | "
            f"{r['whole_success']}/{r['episodes']} = "
            f"{r['whole_rate']:.2f} [{lo:.2f}, {hi:.2f}] | {per_step} | {product} | {r['median_sim_time_s']:.0f} |"
        )
    return rows, "\n".join(lines) + "\n"


def best_controller(rows: list[dict]) -> str | None:
    """The controller (as ``rollout --controller`` takes it) with the most whole assemblies under the default protocol
    (full error, ``in_hand``, the plans' joints), ties broken by the parts it seated; floors never. None without such
    rows."""
    totals: dict[str, tuple[int, int]] = {}
    for r in rows:
        default = r["noise_fraction"] == 1 and r["noise_mode"] == DEFAULT_NOISE_MODE and r["preset"] == "plan"
        if default and r["controller"] not in FLOOR_POLICIES:
            whole, seated = totals.get(r["controller"], (0, 0))
            totals[r["controller"]] = (whole + r["whole_success"], seated + sum(st["success"] for st in r["steps"]))
    return max(totals, key=totals.get) if totals else None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("rollouts", nargs="+", help="rollout results JSON files")
    parser.add_argument(
        "--steps",
        action="append",
        default=[],
        help="KEY=FILE step results (mt0, mt1, eg1, bp1, rnd1; mt1-paper, eg1-paper, ... on the bevelled joints)",
    )
    parser.add_argument("--out", required=True, help="output stem: writes .md and .json")
    args = parser.parse_args(argv)
    docs = [json.loads(Path(p).read_text()) for p in args.rollouts]
    steps = {k: json.loads(Path(v).read_text()) for k, v in (s.split("=", 1) for s in args.steps)}
    rows, table = build(docs, steps)
    doc = {"best_controller": best_controller(rows), "rows": rows, "sources": args.rollouts}
    Path(f"{args.out}.json").write_text(json.dumps(doc, indent=1) + "\n")
    Path(f"{args.out}.md").write_text(table)
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
