"""The task check: every step of a plan proven as a task, and the whole plan as one rollout.

``mani-assembly plan <folder> --out DIR`` ends with it (``--no-task-check`` skips it); on a plan folder alone:
``python -m mani_assembly.evaluation.task_check DIR``. With zero in-hand error and the scripted motion tracker:

- every step as ``AssemblyStep-v1(plan=DIR, step=k)``, the floating gripper, :data:`SEEDS` seeds from
  ``SEED_START``, each episode ending at its first success (``evaluate_task``, what ``mani-assembly evaluate`` runs);
- one whole ``Assembly-v1(plan=DIR)`` rollout, two Pandas, the parts picked from their fixtures (``run_rollouts``,
  what ``mani-assembly rollout --plan DIR`` runs).

A zero-error tracker inserts every step of a sound plan on every seed (the six shipped plans: 600/600 steps), so a
step that fails here is a planner bug (the path, the grasp, the order) or a physics-piece bug (pieces that block the
joint), not a hard task. Per step the check reports inserted k/n, the planner's engagement on the exact solids
(``summary.steps`` of plan.json) and, where a step fails, where its episodes stopped against the success thresholds;
for the rollout its outcome and the first failure. The result is written to ``DIR/task_check.json``
(:data:`TASK_CHECK_SCHEMA_VERSION`).

This lives with the evaluator, not the planner: it runs the simulator's tasks (torch, ManiSkill), which the planner
does not import, and needs nothing of the planner but the plan folder it wrote. The planner's command calls it at
run time (``planners`` sits above ``mani_assembly``; nothing here imports ``planners``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from mani_assembly.evaluation.rollout import failure_text
from mani_assembly.protocol import ASSEMBLY_PRESET, SEED_START

TASK_CHECK_SCHEMA_VERSION = 1
SEEDS = 3
"""Seeds per step (``SEED_START ..``); the whole rollout runs the first of them."""
ROBOT = "floating_panda_gripper"
CONTROLLER = "motion_tracking"
RESULT_FILE = "task_check.json"


def run_task_check(
    plan_dir: str | Path, seeds: int = SEEDS, rollout: bool = True, progress: bool = True, write: bool = True
) -> dict:
    """Run the check on the plan in ``plan_dir``; returns the document (and writes it to ``task_check.json`` beside
    the plan with ``write``). ``rollout=False`` leaves out the whole ``Assembly-v1`` rollout."""
    from tqdm import tqdm

    from mani_assembly.evaluation.rollout import run_rollouts
    from mani_assembly.plans import load_plan

    plan = load_plan(plan_dir)
    folder = plan.path.parent
    engaged = {s["part"]: s for s in (plan.raw.get("summary") or {}).get("steps") or []}
    start, cpu = time.perf_counter(), time.process_time()
    bar = tqdm(total=len(plan.steps) + int(rollout), desc=f"task check {plan.name}", disable=not progress)
    steps = []
    for step in plan.steps:
        bar.set_postfix_str(f"step {step.index} {step.moving}")
        steps.append(_check_step(plan, folder, step, seeds, engaged.get(step.moving, {}), progress))
        bar.update(1)
    whole = None
    if rollout:
        bar.set_postfix_str("Assembly-v1")
        doc = run_rollouts(
            plan=str(folder), controller=CONTROLLER, episodes=1, seed=SEED_START, noise=0.0, progress=False
        )
        episode = doc["episodes"][0]
        keys = ("whole_success", "steps", "failure", "sim_time_s", "transit_collisions", "seated_errors")
        whole = {k: episode[k] for k in keys}
        bar.update(1)
    bar.close()
    result = {
        "schema_version": TASK_CHECK_SCHEMA_VERSION,
        "assembly": plan.name,
        "plan": str(plan.path),
        "clearance_m": plan.raw.get("clearance_m"),  # the per-side gap the physics pieces keep, where recorded
        "protocol": _protocol(seeds, rollout),
        "steps": steps,
        "rollout": whole,
        "passed": all(s["failure"] is None for s in steps) and (whole is None or bool(whole["whole_success"])),
        "cpu_seconds": round(time.process_time() - cpu, 1),
        "wall_seconds": round(time.perf_counter() - start, 1),
    }
    if write:
        (folder / RESULT_FILE).write_text(json.dumps(result, indent=1) + "\n")
    return result


def _check_step(plan, folder: Path, step, seeds: int, measured: dict, progress: bool) -> dict:
    """One step as ``AssemblyStep-v1`` of the plan in ``folder``: ``seeds`` zero-error tracker episodes, each ending
    at its first success, beside what the planner measured of it (``measured``: its summary's engagement)."""
    from mani_assembly.evaluation.runner import evaluate_task

    row = evaluate_task(
        f"{plan.name}/{step.index}",
        CONTROLLER,
        seeds,
        ROBOT,
        0.0,
        None,
        until_success=True,
        preset=ASSEMBLY_PRESET,
        seed_start=SEED_START,
        plan=str(folder),
        progress=progress,
    )
    return {
        "step": step.index,
        "moving": step.moving,
        "inserted": row["once"],
        "episodes": row["episodes"],
        "outcomes": row["outcomes"],
        "engaged_mm": measured.get("engaged_mm"),
        "kind": measured.get("kind"),
        "ends": row["ends"],
        "failure": None if row["once"] == row["episodes"] else step_failure(row),
        "horizon": row["horizon"],
    }


def _protocol(seeds: int, rollout: bool) -> dict:
    """What the check's episodes were held to: the steps' and (with ``rollout``) the whole rollout's."""
    return {
        "steps": {
            "task": "AssemblyStep-v1",
            "robot": ROBOT,
            "controller": CONTROLLER,
            "noise": 0.0,
            "preset": ASSEMBLY_PRESET,
            "seeds": list(range(SEED_START, SEED_START + seeds)),
            "until_success": True,
        },
        "rollout": {"task": "Assembly-v1", "controller": CONTROLLER, "noise": 0.0, "seed": SEED_START}
        if rollout
        else None,
    }


def step_failure(row: dict) -> str:
    """Why a step's episodes failed: where each failing seed stopped against what success asks."""
    seeds = range(SEED_START, SEED_START + row["episodes"])
    parts = [f"seed {seed}: {_end_reason(end)}" for seed, ok, end in zip(seeds, row["outcomes"], row["ends"]) if not ok]
    return f"not inserted within {row['horizon']} control steps ({'; '.join(parts)})"


def _end_reason(end: dict) -> str:
    why = []
    if end["depth_mm"] < end["need_depth_mm"]:
        why.append(f"stopped {end['depth_mm']:.1f} mm deep of the {end['need_depth_mm']:.1f} mm needed")
    if end["lateral_mm"] > end["max_lateral_mm"]:
        why.append(f"{end['lateral_mm']:.1f} mm off the axis (at most {end['max_lateral_mm']:.1f})")
    if end["angle_deg"] > end["max_angle_deg"]:
        why.append(f"{end['angle_deg']:.1f} deg off the assembled orientation (at most {end['max_angle_deg']:.0f})")
    return ", ".join(why) or "success only between control steps"


def format_task_check(doc: dict) -> str:
    """The check as a short table: per step inserted k/n, engaged mm and the failure; then the whole rollout."""
    p = doc["protocol"]["steps"]
    seeds = f"seeds {p['seeds'][0]}-{p['seeds'][-1]}" if len(p["seeds"]) > 1 else f"seed {p['seeds'][0]}"
    width = max([4, *(len(s["moving"]) for s in doc["steps"])])
    lines = [
        f"task check of {doc['assembly']}: AssemblyStep-v1, {p['robot']}, zero error, {p['controller']}, {seeds}",
        f"{'step':>4}  {'part':<{width}}  inserted  engaged mm  failure",
    ]
    for s in doc["steps"]:
        engaged = "-" if s["engaged_mm"] is None else f"{s['engaged_mm']:.2f}"
        if s["kind"] == "placement":
            engaged += " (placement)"
        lines.append(
            f"{s['step']:>4}  {s['moving']:<{width}}  {s['inserted']}/{s['episodes']:<6}  {engaged:>10}  "
            f"{s['failure'] or ''}".rstrip()
        )
    whole = doc["rollout"]
    if whole is None:
        lines.append("whole assembly: not run")
    else:
        seed = doc["protocol"]["rollout"]["seed"]
        done = sum(1 for s in whole["steps"] if s["success"])
        if whole["whole_success"]:
            outcome = f"assembled, {done} insertions"
        else:
            outcome = f"FAILED at {failure_text(whole['failure'])}; {done} insertions done"
        lines.append(
            f"whole assembly (Assembly-v1, two Pandas, zero error, seed {seed}): {outcome}, "
            f"{whole['sim_time_s']:.1f} s simulated"
        )
    lines.append(f"task check: {doc['cpu_seconds']:.1f} CPU s, {doc['wall_seconds']:.1f} s wall")
    return "\n".join(lines)


def failure_message(doc: dict, where: str | Path) -> str | None:
    """None when every step inserted on every seed and the rollout completed; else what failed, and that it is a
    bug to report (``where``: the task_check.json written)."""
    failed = [
        f"step {s['step']} ({s['moving']}) inserted {s['inserted']}/{s['episodes']}: {s['failure']}"
        for s in doc["steps"]
        if s["failure"]
    ]
    whole = doc["rollout"]
    if whole is not None and not whole["whole_success"]:
        failed.append(f"the whole Assembly-v1 rollout failed at {failure_text(whole['failure'])}")
    if not failed:
        return None
    head = f"task check FAILED for {doc['assembly']}: {'; '.join(failed)}. "
    stalled = whole is not None and (whole["failure"] or {}).get("reason") == "insertion_stuck"
    if stalled and len(failed) == 1:  # every step inserted alone; only the whole rollout stalled
        return head + _stacked_clearance_advice(whole.get("seated_errors") or {}, doc.get("clearance_m"), where)
    return head + (
        "A zero-error tracker inserts every step of a sound plan, so this is a planner or physics-piece bug: please "
        f"report it with {where} and the CAD folder"
    )


def _stacked_clearance_advice(seated: dict, clearance_m: float | None, where: str | Path) -> str:
    """Why a step that inserts alone (its neighbours at their planned poses) can stall in the whole rollout, where
    they stand as they seated, with how far off they stood (``seated``: the rollout's ``seated_errors``) beside the
    plan's clearance (``clearance_m``, per side, where the plan records it)."""
    worst = sorted(seated.items(), key=lambda kv: -kv[1]["position_mm"])[:3]
    stood = ", ".join(f"{n} {e['position_mm']:.2f} mm / {e['angle_deg']:.2f} deg" for n, e in worst) or "none seated"
    gap = f"; the plan's clearance: {clearance_m * 1e3:.2f} mm a side" if clearance_m else ""
    return (
        "Every step inserts alone in AssemblyStep-v1, where the other parts stand at their planned poses; in the whole "
        f"rollout they stand where they seated (off their planned poses, relative to the first part: {stood}{gap}). A "
        "part that goes through two or more parts jams when their offsets use up its own clearance (the joints' "
        "clearances stack): plan with a larger --clearance, or give that part's holes more clearance in the CAD. If "
        f"the offsets are far below the clearance, report it with {where} and the CAD folder"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mani_assembly.evaluation.task_check", description=__doc__)
    parser.add_argument("plan", help="a plan folder or plan.json")
    parser.add_argument("--seeds", type=int, default=SEEDS, help=f"seeds per step (default {SEEDS})")
    parser.add_argument("--no-rollout", action="store_true", help="leave out the whole Assembly-v1 rollout")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    return report_task_check(args.plan, args.seeds, not args.no_rollout, not args.quiet)


def report_task_check(plan_dir: str | Path, seeds: int = SEEDS, rollout: bool = True, progress: bool = True) -> int:
    """Run the check, print its table, write ``task_check.json``; 0 when it passed, 1 (and the message on stderr)
    when it did not."""
    doc = run_task_check(plan_dir, seeds=seeds, rollout=rollout, progress=progress)
    print(format_task_check(doc))
    where = Path(doc["plan"]).parent / RESULT_FILE
    print(f"wrote {where}")
    message = failure_message(doc, where)
    if message:
        print(message, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
