"""Plan one assembly end to end: the sequence, grasps and IK in each orientation tried (:mod:`planners.sequence`),
the fixtures and their layout, the arms' motions (:mod:`planners.motions`), and the plan folder
(:mod:`planners.writer`). ``plan_assembly`` is what ``mani-assembly plan`` runs.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from mani_assembly.plans import relpath
from planners.fixtures import Fixture, FixtureError, layout
from planners.motion import TRANSIT_CLEARANCE_M, CpuDeadline, seed_ompl
from planners.motions import MotionPlanner, PlanningError, check_descents, plan_motions
from planners.part_input import poses_file, unit_scale
from planners.parts import PartGeom, load_parts
from planners.problem import N_SPREAD, AssemblyProblem, Step
from planners.sequence import search_sequence
from planners.summary import plan_summary
from planners.workcell import Workcell, load_workcell
from planners.writer import PlannedAssembly, write_plan_folder

FIXTURE_GAP_M = 0.02
LAYOUT_VARIANTS = ((0, True), (1, True), (2, True), (3, True), (0, False), (1, False), (2, False), (3, False))
"""Fixture layouts ``(variant, hand footprints kept clear)`` tried in turn (:func:`planners.fixtures.layout`)
until every motion is planned."""
KEEP_OUT_M = 0.05
"""No fixture within this distance (xy) of the assembly's footprint: nothing is picked from beneath it."""


def _rot(axis: str, degrees: float) -> np.ndarray:
    a = np.deg2rad(degrees)
    c, s = np.cos(a), np.sin(a)
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis].round(12)


ORIENTATIONS = (
    ("as_modelled", np.eye(3)),
    ("upside_down", _rot("x", 180)),
    ("on_side_x+", _rot("y", 90)),
    ("on_side_x-", _rot("y", -90)),
    ("on_side_y+", _rot("x", -90)),
    ("on_side_y-", _rot("x", 90)),
)
"""Orientations tried for the subassembly at the assembly area, in this order (the first that plans is kept)."""


def plan_assembly(
    folder: str | Path,
    out: str | Path,
    units: str = "m",
    name: str | None = None,
    base: str | None = None,
    seed: int = 0,
    budget: int = 400,
    time_limit: float = 300.0,
    workcell: str | Path | None = None,
    progress: bool = True,
    poses: str | Path | None = None,
    repair: bool = False,
    clearance: float | None = None,
    cache_dir: Path | None = None,
    reference: bool = True,
    coacd_seconds: float | None = None,
    gravity_pass: bool = False,
    max_pieces: int | None = None,
) -> dict[str, Any]:
    """Plan the assembly whose part meshes are in ``folder``; write ``out/plan.json`` and ``out/fixtures/``.

    ``budget``: (part, direction) evaluations per orientation tried, the count that decides the plan.
    ``time_limit``: CPU seconds of this process the parts and the sequence search may take, a safety net only:
    reaching it raises :class:`planners.motion.SafetyLimitError` (so does one RRT-connect call past
    :data:`planners.motion.RRT_CPU_SECONDS`); nothing the plan depends on is measured in time.
    ``gravity_pass``: search every orientation without upward insertions first, then (if none plans) the full
    search; off by default (the six shipped plans were made without it).
    ``poses``, ``repair``, ``clearance``, ``coacd_seconds``, ``max_pieces``: see :func:`planners.parts.load_parts`. With
    ``reference``, the fixed reference workload (:func:`planners.reference.reference_cpu_seconds`) is timed first in
    this process, and the summary gives the planning cost as a ratio to it as well as in CPU seconds.
    Writes into a temporary folder beside ``out`` and renames it into place, so nothing half-written is left.
    Returns a summary (timings, evaluations, checks).
    """
    ref_cpu = _reference_cpu_seconds() if reference else None
    clock = _Clock()
    folder = Path(folder)
    job = _Job(
        folder=folder,
        out=Path(out),
        name=name or (folder.parent.name if folder.name == "parts" else folder.name),
        units=units,
        base=base,
        seed=seed,
        budget=budget,
        time_limit=time_limit,
        workcell=workcell,
        progress=progress,
        poses=poses,
        repair=repair,
        clearance=clearance,
        cache_dir=cache_dir,
        coacd_seconds=coacd_seconds,
        gravity_pass=gravity_pass,
        max_pieces=max_pieces,
    )
    return _run_stages(job, clock, ref_cpu)


@dataclass(frozen=True)
class _Job:
    """What :func:`plan_assembly` was asked to plan, the paths and the name resolved."""

    folder: Path
    out: Path
    name: str
    units: str
    base: str | None
    seed: int
    budget: int
    time_limit: float
    workcell: str | Path | None
    progress: bool
    poses: str | Path | None
    repair: bool
    clearance: float | None
    cache_dir: Path | None
    coacd_seconds: float | None
    gravity_pass: bool
    max_pieces: int | None


def _run_stages(job: _Job, clock: _Clock, ref_cpu: float | None) -> dict[str, Any]:
    """The five stages, one step of the progress bar each: the parts, the sequence, the fixtures, the motions and
    the plan folder; returns the summary."""
    seed_ompl(job.seed)
    bar = tqdm(total=5, desc=f"plan {job.name}", disable=not job.progress)
    gate: list = []
    with clock.stage("parts", wall=False):
        parts = _load_parts(job, gate)
    poses = poses_file(job.folder, job.poses)
    _check_base(job.base, parts)
    cell = load_workcell(job.workcell)
    _next_stage(bar, "sequence")
    with clock.stage("search"):
        deadline = CpuDeadline.after(job.time_limit, start=clock.cpu)  # the parts and the search together
        problem, steps, attempts = _search_orientations(job, parts, cell, deadline)
    _next_stage(bar, "fixtures")
    root = _root_of(steps, [p.name for p in parts])
    fixtures = _fixtures(problem, steps, root)
    _next_stage(bar, "motions")
    with clock.stage("motion"):
        root_grasp = np.linalg.inv(problem.T) @ steps[0].grasp_h_pose
        motions = _lay_out_and_move(job.name, problem, steps, root, root_grasp, fixtures, job.progress)
    _next_stage(bar, "writing")
    summary = plan_summary(job.name, parts, problem, steps, root, attempts, motions.record(), gate)
    summary |= clock.totals(ref_cpu)  # before writing, so that plan.json records them
    write_plan_folder(
        PlannedAssembly(
            out=job.out,
            name=job.name,
            folder=job.folder,
            parts=parts,
            assembly_frame=problem.T,
            steps=steps,
            root=root,
            root_grasp=root_grasp,
            fixtures=fixtures,
            fixture_poses=motions.fixture_poses,
            setup=motions.setup,
            per_step=motions.per_step,
            summary=summary,
            seed=job.seed,
            workcell=cell,
            mesh_scale=unit_scale(job.units),
            optional={
                "clearance_m": clearance_m(parts, job.clearance),
                "poses_file": None if poses is None else relpath(poses, job.out),
                "units_in": job.units,
                "transit_clearance_m": TRANSIT_CLEARANCE_M,
            },
        )
    )
    bar.update(1)
    bar.close()
    return summary


def _load_parts(job: _Job, report: list) -> list[PartGeom]:
    """The job's parts (:func:`planners.parts.load_parts`), the collision gate's numbers per part appended to
    ``report``."""
    return load_parts(
        job.folder,
        job.units,
        poses=job.poses,
        repair=job.repair,
        clearance=job.clearance,
        cache_dir=job.cache_dir,
        report=report,
        coacd_seconds=job.coacd_seconds,
        max_pieces=job.max_pieces,
    )


def _check_base(base: str | None, parts: list[PartGeom]) -> None:
    names = [p.name for p in parts]
    if base is not None and base not in names:
        raise PlanningError(f"base part {base!r} is not one of: {', '.join(names)}")


def _reference_cpu_seconds() -> float:
    from planners.reference import reference_cpu_seconds

    return reference_cpu_seconds()


class _Clock:
    """Wall and CPU seconds of this process since planning began, and per stage."""

    def __init__(self) -> None:
        self.wall, self.cpu = time.time(), time.process_time()
        self.seconds: dict[str, float] = {}
        self.cpu_seconds: dict[str, float] = {}

    @contextmanager
    def stage(self, name: str, wall: bool = True) -> Iterator[None]:
        wall_0, cpu_0 = time.time(), time.process_time()
        yield
        if wall:
            self.seconds[name] = round(time.time() - wall_0, 2)
        self.cpu_seconds[name] = round(time.process_time() - cpu_0, 2)

    def totals(self, reference_cpu: float | None) -> dict:
        """The summary's timings: per stage and in all, and the CPU total as a ratio to the reference workload's
        CPU seconds (None: not timed)."""
        out: dict = {
            "seconds": {**self.seconds, "total": round(time.time() - self.wall, 2)},
            "cpu_seconds": {**self.cpu_seconds, "total": round(time.process_time() - self.cpu, 2)},
        }
        if reference_cpu is not None:
            out["reference_cpu_seconds"] = round(reference_cpu, 3)
            out["reference_ratio"] = round(out["cpu_seconds"]["total"] / reference_cpu, 2)
        return out


def _next_stage(bar: tqdm, stage: str) -> None:
    bar.update(1)
    bar.set_postfix_str(stage)


def _search_orientations(
    job: _Job, parts: list[PartGeom], workcell: Workcell, deadline: CpuDeadline
) -> tuple[AssemblyProblem, list[Step], list[dict]]:
    """The sequence search in each orientation in turn until one plans (with the job's ``base`` first, if given): every
    orientation with :data:`planners.problem.N_GRASPS` grasps per part, then (if none worked) again with stepped
    fixture floors where a flat one fails the drop test (:func:`planners.fixtures.build_fixture`), then with
    :data:`planners.problem.N_SPREAD` more grasps spread over each part (stepped floors too). The first grasps keep
    their indices, so the cached fixtures stay valid. With ``gravity_pass``, a first round allows no upward
    insertion anywhere in the sequence; otherwise upward insertions are only tried last at each node. Returns the
    problem that planned, its steps and every attempt; raises :class:`PlanningError` naming the deepest node
    reached."""
    shared: dict = {}  # hulls, grasps and fixtures do not depend on the orientation: computed once
    part_names = [p.name for p in parts]
    rounds = [(o, r, 0, False, False) for o, r in ORIENTATIONS] if job.gravity_pass else []
    rounds += [(o, r, 0, True, False) for o, r in ORIENTATIONS] + [(o, r, 0, True, True) for o, r in ORIENTATIONS]
    rounds += [(o, r, N_SPREAD, True, True) for o, r in ORIENTATIONS]
    attempts: list[dict] = []
    for orient_name, rot, n_spread, upward, stepped in rounds:
        problem = AssemblyProblem(parts, workcell, rot, job.seed, shared, n_spread, stepped_fixtures=stepped)
        steps = search_sequence(problem, job.budget, deadline, allow_upward=upward, base=job.base)
        attempts.append(
            {
                "orientation": orient_name,
                "extra_grasps": n_spread,
                "upward_allowed": upward,
                **({"stepped_fixtures": True} if stepped else {}),
                "evaluations": problem.stats.evaluations,
                "deepest": problem.stats.deepest,
                "failure": problem.stats.deepest_failure,
            }
        )
        if steps is not None and (job.base is None or _root_of(steps, part_names) == job.base):
            return problem, steps, attempts
    best = max(attempts, key=lambda a: a["deepest"])
    f = best["failure"]
    raise PlanningError(
        f"{job.name}: no feasible assembly plan. Deepest node: {f.get('depth')} parts removed "
        f"({best['orientation']}); there, part {f.get('part')!r} failed the {f.get('check')} check: "
        f"{f.get('detail')}. Tried (orientation, extra grasps, upward insertions allowed): "
        f"{[(a['orientation'], a['extra_grasps'], a['upward_allowed']) for a in attempts]}"
        f" (the last {len(ORIENTATIONS) * 2} with stepped fixture floors where a flat one fails the drop test)"
    )


def _fixtures(problem: AssemblyProblem, steps: list[Step], root: str) -> dict[str, Fixture]:
    """Each part's fixture for the grasp it is picked with: the first part's for the holding grasp, the others' for
    the inserting grasps; the first part first, then the others in assembly order."""
    fixtures = {root: problem.fixture(root, problem.grasps[root].index(steps[0].grasp_h))}
    for s in steps:
        fixtures[s.part] = problem.fixture(s.part, problem.grasps[s.part].index(s.grasp_m))
    return fixtures


@dataclass
class _Motions:
    """The fixture layout that planned, and the arms' motions planned on it."""

    variant: int
    hands: bool  # the descending hands' footprints were kept clear of the other fixtures
    fixture_poses: dict[str, np.ndarray]  # fixture frame -> world
    setup: list[dict]
    per_step: list[list[dict]]
    rrt_calls: int
    failures: list[str]  # the layouts tried before this one, each with why it failed

    def record(self) -> dict:
        """What the summary records of the motions and their layout."""
        return {
            "rrt_calls": self.rrt_calls,
            "layout_variant": [self.variant, self.hands],
            "layout_failures": self.failures,
        }


def _lay_out_and_move(
    name: str,
    problem: AssemblyProblem,
    steps: list[Step],
    root: str,
    root_grasp: np.ndarray,
    fixtures: dict[str, Fixture],
    progress: bool,
) -> _Motions:
    """The fixtures laid out in the pick area (the first part's nearest the holding arm, then the others in
    assembly order, none within :data:`KEEP_OUT_M` of the assembly's footprint) and the motions planned on that
    layout, trying :data:`LAYOUT_VARIANTS` in turn while one leaves a pick unreachable or a motion unplanned."""
    cell = problem.workcell
    ordered = list(fixtures.values())
    allv = np.concatenate(list(problem.world_verts.values()))
    lo, hi = allv.min(axis=0) - KEEP_OUT_M, allv.max(axis=0) + KEEP_OUT_M
    keep_out = (lo[0], lo[1], hi[0], hi[1])
    failures: list[str] = []
    for variant, hands in LAYOUT_VARIANTS:
        try:
            origins = layout(ordered, cell.pick_center, cell.pick_size, FIXTURE_GAP_M, keep_out, variant, hands)
            fixture_poses = {f.part: o for f, o in zip(ordered, origins, strict=True)}
            planner = MotionPlanner(problem, fixtures, fixture_poses)
            check_descents(problem, steps, planner, root, root_grasp)
            # the motions start from a fresh RNG, as from a new planner: the plan does not depend on the check
            planner.rng, planner.last_collision = np.random.default_rng(0), ""
            setup, per_step, stats = plan_motions(problem, steps, planner, root, root_grasp, progress)
            return _Motions(variant, hands, fixture_poses, setup, per_step, stats["rrt_calls"], failures)
        except (PlanningError, FixtureError) as exc:
            failures.append(f"layout {variant}{'' if hands else ' (dense)'}: {exc}")
    raise PlanningError(f"{name}: no fixture layout gives plannable motions: " + "; ".join(failures))


def clearance_m(parts: list[PartGeom], clearance: float | None) -> float | None:
    """The clearance the physics pieces were shrunk for (None: the pieces are the meshes' own)."""
    from mani_assembly.cad import DEFAULT_CLEARANCE_M

    if not any("clearance" in p.pieces_source for p in parts):
        return None
    return float(DEFAULT_CLEARANCE_M if clearance is None else clearance)


def _root_of(steps: list[Step], names: list[str]) -> str:
    placed = {s.part for s in steps}
    (root,) = [n for n in names if n not in placed]
    return root
