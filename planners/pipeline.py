"""Plan one assembly end to end: sequence + grasps + IK (search, :mod:`planners.sequence`), fixtures and their
layout, RRT-connect motions, and the plan folder (:mod:`planners.writer`). ``plan_assembly`` is what
``mani-assembly plan`` runs.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from mani_assembly.geometry.collide import collides, group_manager, hulls_body, pieces_body, rigid_inverse, translation
from mani_assembly.geometry.engagement import PLACEMENT_M, engaged_length_exact
from mani_assembly.plans import relpath, segment_entry
from planners.fixtures import Fixture, FixtureError, layout
from planners.motion import RESOLUTION, RRT_CHECKS, path_valid, rrt_connect, seed_ompl, segment_valid
from planners.parts import PartGeom, load_parts, unit_scale
from planners.robot import FINGER_MAX, PandaArm
from planners.sequence import N_SPREAD, AssemblyProblem, Step
from planners.workcell import Workcell, load_workcell
from planners.writer import PlannedAssembly, write_plan_folder

PREGRASP_M = 0.08
RETREAT_M = 0.06
LIFT_EXTRA_M = 0.03
CART_STEP_M = 0.01
RRT_TRIES = 2
"""RRT-connect calls per motion before giving up (OMPL's RNG moves on between them)."""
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


class PlanningError(RuntimeError):
    """The assembly could not be planned; the message names the deepest node and the check that failed there."""


class MotionPlanner:
    """Environment bookkeeping for the RRT-connect motions between steps."""

    def __init__(self, pb: AssemblyProblem, fixtures: dict[str, Fixture], fixture_poses: dict[str, np.ndarray]):
        self.pb = pb
        self.fixture_bodies = {n: pieces_body(f.pieces).set_pose(fixture_poses[n]) for n, f in fixtures.items()}
        # part pose (CAD frame -> world) in its fixture
        self.pick_pose = {n: fixture_poses[n] @ f.part_in_fixture for n, f in fixtures.items()}
        self.waiting_bodies = {n: hulls_body(pb.hulls[n]).set_pose(self.pick_pose[n]) for n in fixtures}
        self.rng = np.random.default_rng(0)
        self.last_collision = ""

    def lift_height(self, name: str) -> float:
        """How far a pick lifts ``name`` straight up: its height as it stands in its fixture (turned for the grasp)
        or as assembled, whichever is more, plus ``LIFT_EXTRA_M``, at least 5 cm. The assembled height alone left the
        gamepad's top shell and the stool's seat and stretcher in their 6-7 cm pockets, dragged over the walls by the
        transfer; where it is the larger, the plans keep the lifts (and the paths) they had."""
        vertices = np.asarray(self.pb.parts[name].vertices)
        standing = float(np.ptp(vertices @ self.pick_pose[name][2, :3]))
        return max(max(standing, float(np.ptp(vertices[:, 2]))) + LIFT_EXTRA_M, 0.05)

    def env(self, assembled, waiting) -> list:
        """Obstacles as ``(name, bodies)``: the table, the fixtures, the parts at the assembly area, the parts in
        their fixtures."""
        groups = [("table", [self.pb.table]), ("fixtures", list(self.fixture_bodies.values()))]
        if assembled:
            groups.append(("assembled parts", [self.pb.bodies[n].set_pose(np.eye(4)) for n in sorted(assembled)]))
        for n in sorted(waiting):
            groups.append((f"{n} in its fixture", [self.waiting_bodies[n]]))
        return groups

    def validity(
        self,
        arm: PandaArm,
        opening: float,
        env,
        other: tuple[PandaArm, np.ndarray, float] | None,
        carried: tuple[str, np.ndarray] | None,
    ):
        """A state validity test ``valid(q, diagnose=True)`` for ``arm`` with fingers opened ``opening``: joint
        limits, then the arm (and what it carries) against all obstacles in one broadphase query and against the
        other arm. With ``diagnose``, a collision is named in :attr:`last_collision` (one query per obstacle)."""
        merged = group_manager([b for _, bodies in env for b in bodies])
        carried_body = self.pb.cad_bodies[carried[0]] if carried else None
        g_inv = rigid_inverse(carried[1]) if carried else None

        def name_hit(manager, who: str) -> None:
            for what, bodies in env:
                if collides(manager, group_manager(bodies)):
                    self.last_collision = f"{who} vs {what}"
                    return
            self.last_collision = f"{who} vs the other arm"

        def valid(q: np.ndarray, diagnose: bool = True) -> bool:
            if not arm.within_limits(q):
                if diagnose:
                    self.last_collision = f"{arm.name} outside its joint limits"
                return False
            other_mgr = None
            if other is not None:
                other_mgr = other[0].set_config(other[1], other[2]).manager
            arm.set_config(q, opening)
            if collides(arm.manager, merged) or (other_mgr is not None and collides(arm.manager, other_mgr)):
                if diagnose:
                    name_hit(arm.manager, arm.name)
                return False
            if carried_body is not None:
                carried_body.set_pose(arm.fk(q) @ g_inv)
                if collides(carried_body.manager, merged) or (
                    other_mgr is not None and collides(carried_body.manager, other_mgr)
                ):
                    if diagnose:
                        name_hit(carried_body.manager, f"carried {carried[0]}")
                    return False
            return True

        return valid

    def cartesian(self, arm: PandaArm, q0: np.ndarray, offset: np.ndarray, valid) -> list[np.ndarray] | None:
        """Joint path moving the TCP by ``offset`` (world) in a straight line, IK seeded along the way."""
        start = arm.fk(q0)
        n = max(1, int(np.ceil(np.linalg.norm(offset) / CART_STEP_M)))
        path = [q0]
        for k in range(1, n + 1):
            q = arm.ik(translation(offset * k / n) @ start, [path[-1]], max_iters=60)
            if q is None or np.abs(q - path[-1]).max() > 0.3:
                self.last_collision = f"{arm.name}: no IK continuation {k}/{n} along the straight line"
                return None
            if not valid(q):
                return None
            path.append(q)
        if not path_valid(valid, path):  # the joint-space interpolation between the IK waypoints too
            self.last_collision = f"{arm.name}: collision between the straight line's waypoints ({self.last_collision})"
            return None
        return path

    def retreat(self, arm: PandaArm, q0: np.ndarray, offset: np.ndarray, valid) -> list[np.ndarray]:
        """Back off in a straight line (full, then half length); if neither is feasible stay put (the RRT that
        follows starts from here)."""
        for scale in (1.0, 0.5):
            path = self.cartesian(arm, q0, offset * scale, valid)
            if path is not None:
                return path
        return [q0]

    def descent(self, arm: PandaArm, tcp_grasp: np.ndarray, seeds, valid, tries: int = 8) -> list[np.ndarray] | None:
        """Straight-down approach to a grasp: IK at the grasp, then up to the pre-grasp, returned top-down. IK
        solutions from the given seeds and then from random ones are tried until one is collision-free with a
        collision-free straight line up. The random seeds come from a fixed generator, so a descent's outcome does
        not depend on what was planned before it (:func:`check_descents` tests exactly what the plan will do)."""
        rng = np.random.default_rng(0)
        candidates = [*seeds, *(rng.uniform(arm.lower, arm.upper) for _ in range(tries))]
        reason = f"{arm.name}: grasp pose out of reach"
        for seed in candidates:
            q = arm.ik(tcp_grasp, [seed])
            if q is None:
                continue
            if not valid(q):
                reason = self.last_collision
                continue
            up = self.cartesian(arm, q, np.array([0.0, 0.0, PREGRASP_M]), valid)
            if up is not None:
                return up[::-1]
            reason = self.last_collision
        self.last_collision = reason
        return None

    def regrasp(self, arm: PandaArm, start, q_grasp, tcp_grasp, valid, valid_in):
        """Joint paths from ``start`` to a pre-grasp and straight in to ``q_grasp`` (TCP ``tcp_grasp``): pre-grasps
        at 6, 3 and 1.5 cm back along the approach are tried; the last resort plans straight to the grasp.
        ``valid`` checks the transit (old opening), ``valid_in`` the approach (new opening). Returns (transit,
        approach) or None."""
        approach = tcp_grasp[:3, 2]
        for dist in (RETREAT_M, RETREAT_M / 2, RETREAT_M / 4):
            pre = translation(-approach * dist) @ tcp_grasp
            q_pre = arm.ik(pre, [q_grasp, start, *(self.rng.uniform(arm.lower, arm.upper) for _ in range(2))])
            if q_pre is None or not valid(q_pre) or not valid_in(q_pre):
                continue
            inn = self.cartesian(arm, q_pre, approach * dist, valid_in)
            if inn is None:
                continue
            if np.abs(inn[-1] - q_grasp).max() > 1e-3:  # another IK branch at the grasp: join it in joint space
                if not segment_valid(valid_in, inn[-1], q_grasp, RESOLUTION):
                    continue
            inn = [*inn[:-1], q_grasp] if np.abs(inn[-1] - q_grasp).max() <= 1e-3 else [*inn, q_grasp]
            mid = self.connect(arm, start, q_pre, valid)
            if mid is not None:
                return mid, inn
        mid = self.connect(arm, start, q_grasp, valid_in)
        return None if mid is None else ([start], mid)

    def connect(self, arm, start, goal, valid) -> list[np.ndarray] | None:
        if not valid(start):
            self.last_collision = f"start configuration invalid: {self.last_collision}"
            return None
        if not valid(goal):
            self.last_collision = f"goal configuration invalid: {self.last_collision}"
            return None
        path = None
        for _ in range(RRT_TRIES):
            path = rrt_connect(arm, start, goal, lambda q: valid(q, False), self.rng, max_checks=RRT_CHECKS)
            if path is not None:
                break
        if path is None:
            self.last_collision = f"RRT-connect found no path in {RRT_TRIES} x {RRT_CHECKS} state checks"
        return path


_segment = segment_entry


def check_descents(pb: AssemblyProblem, steps: list[Step], mp: MotionPlanner, root: str, root_grasp: np.ndarray):
    """Before any RRT: can every pick of this fixture layout be reached straight down, collision-free, with the
    other arm where it will be (the inserting arm at home for the first pick, the holding arm at each step's hold)?
    Raises :class:`PlanningError` naming the first that cannot (the same tests :func:`plan_motions` makes)."""
    ins, hol = pb.inserter, pb.holder
    home = pb.workcell.home_q
    waiting = {s.part for s in steps}
    first = steps[0]
    valid_o = mp.validity(hol, first.grasp_h.finger_opening(), mp.env([], waiting), (ins, home, FINGER_MAX), None)
    if mp.descent(hol, mp.pick_pose[root] @ root_grasp, [home, first.q_hold], valid_o) is None:
        raise PlanningError(f"motion: holder cannot descend onto {root} in its fixture ({mp.last_collision})")
    assembled = {root}
    for step in steps:
        gm_used = np.linalg.inv(pb.T) @ step.grasp_m_pose
        env_w = mp.env(assembled, waiting - {step.part})
        other = (hol, step.q_hold, step.grasp_h.finger_opening())
        valid_o = mp.validity(ins, step.grasp_m.finger_opening(), env_w, other, None)
        if mp.descent(ins, mp.pick_pose[step.part] @ gm_used, [home, step.q_insert[0]], valid_o) is None:
            raise PlanningError(f"motion: inserter cannot descend onto {step.part} ({mp.last_collision})")
        waiting.discard(step.part)
        assembled = assembled | {step.part}


def plan_motions(
    pb: AssemblyProblem, steps: list[Step], mp: MotionPlanner, root: str, root_grasp: np.ndarray, progress: bool
) -> tuple[list[dict], list[list[dict]], dict]:
    """RRT-connect and straight-line joint paths for the whole plan: setup segments and per-step segments."""
    ins, hol = pb.inserter, pb.holder
    home = pb.workcell.home_q
    open_ = FINGER_MAX
    order = [s.part for s in steps]
    waiting = set(order)
    stats = {"rrt_calls": 0}

    def need(path, what):
        if path is None:
            raise PlanningError(f"motion: no collision-free path for {what} (last collision: {mp.last_collision})")
        return path

    # --- setup: the holding arm picks the first part and brings it to the assembly area -----------------------
    first = steps[0]
    hold_opening = first.grasp_h.finger_opening()
    tcp_pick = mp.pick_pose[root] @ root_grasp
    env = mp.env([], waiting | {root})
    valid = mp.validity(hol, hold_opening, env, (ins, home, open_), None)
    env_pick = mp.env([], waiting)
    valid_c = mp.validity(hol, hold_opening, env_pick, (ins, home, open_), (root, root_grasp))
    valid_o = mp.validity(hol, hold_opening, env_pick, (ins, home, open_), None)
    down = mp.descent(hol, tcp_pick, [home, first.q_hold], valid_o)
    need(down, f"holder descending onto {root} in its fixture")
    q_pre = down[0]
    setup = []
    stats["rrt_calls"] += 1
    setup.append(
        _segment(
            "holder",
            "to_pick",
            need(mp.connect(hol, home, q_pre, valid), f"holder to {root}"),
            hold_opening,
            None,
            [],
            waiting | {root},
            home,
            open_,
        )
    )
    up = need(mp.cartesian(hol, down[-1], np.array([0, 0, mp.lift_height(root)]), valid_c), f"holder lifting {root}")
    setup.append(_segment("holder", "approach", down, hold_opening, None, [], waiting, home, open_))
    setup.append(_segment("holder", "lift", up, hold_opening, root, [], waiting, home, open_))
    stats["rrt_calls"] += 1
    setup.append(
        _segment(
            "holder",
            "transfer",
            need(mp.connect(hol, up[-1], first.q_hold, valid_c), f"holder bringing {root} to the assembly area"),
            hold_opening,
            root,
            [],
            waiting,
            home,
            open_,
        )
    )

    per_step: list[list[dict]] = []
    q_ins_prev = home
    assembled = {root}
    prev: Step | None = None
    for step in tqdm(steps, desc="motions", disable=not progress, leave=False):
        segs = []
        gm_used = np.linalg.inv(pb.T) @ step.grasp_m_pose  # the inserting grasp actually used (CAD frame)
        opening_m = step.grasp_m.finger_opening()
        opening_h = step.grasp_h.finger_opening()
        if prev is not None:
            if prev.held != step.held or prev.grasp_h is not step.grasp_h:
                # regrasp: the inserting arm still holds the part it just inserted; the holder opens to its
                # pre-grasp width, backs off, moves to a pre-grasp on the new grasp and goes straight in
                env = mp.env(assembled, waiting)
                ins_at = (ins, q_ins_prev, prev.grasp_m.finger_opening())
                opening_prev = prev.grasp_h.finger_opening()
                valid = mp.validity(hol, opening_prev, env, ins_at, None)
                valid_in = mp.validity(hol, opening_h, env, ins_at, None)
                back = mp.retreat(hol, prev.q_hold, -prev.grasp_h_pose[:3, 2] * RETREAT_M, valid)
                stats["rrt_calls"] += 1
                moves = need(
                    mp.regrasp(hol, back[-1], step.q_hold, step.grasp_h_pose, valid, valid_in),
                    f"holder regrasp onto {step.held}",
                )
                mid, inn = moves
                segs.append(
                    _segment(
                        "holder",
                        "regrasp",
                        back + mid[1:],
                        opening_prev,
                        None,
                        assembled,
                        waiting,
                        q_ins_prev,
                        prev.grasp_m.finger_opening(),
                    )
                )
                segs.append(
                    _segment(
                        "holder",
                        "approach",
                        inn,
                        opening_h,
                        None,
                        assembled,
                        waiting,
                        q_ins_prev,
                        prev.grasp_m.finger_opening(),
                    )
                )
            # release: the inserting arm opens and backs off along its approach
            env = mp.env(assembled, waiting)
            opening_rel = prev.grasp_m.finger_opening()
            valid = mp.validity(ins, opening_rel, env, (hol, step.q_hold, opening_h), None)
            back = mp.retreat(ins, q_ins_prev, -prev.grasp_m_pose[:3, 2] * RETREAT_M, valid)
            segs.append(
                _segment("inserter", "release", back, opening_rel, None, assembled, waiting, step.q_hold, opening_h)
            )
            q_from, opening_from = back[-1], opening_rel
        else:
            q_from, opening_from = home, opening_m
        # to the fixture (fingers as they were released; they open to this pick's width at the pre-grasp), pick,
        # carry to the pre-insertion pose, insert
        tcp_pick = mp.pick_pose[step.part] @ gm_used
        env = mp.env(assembled, waiting)
        valid = mp.validity(ins, opening_from, env, (hol, step.q_hold, opening_h), None)
        env_w = mp.env(assembled, waiting - {step.part})
        valid_o = mp.validity(ins, opening_m, env_w, (hol, step.q_hold, opening_h), None)
        valid_c = mp.validity(ins, opening_m, env_w, (hol, step.q_hold, opening_h), (step.part, gm_used))
        down = need(mp.descent(ins, tcp_pick, [home, step.q_insert[0]], valid_o), f"descending onto {step.part}")
        q_pre = down[0]
        stats["rrt_calls"] += 1
        segs.append(
            _segment(
                "inserter",
                "to_pick",
                need(mp.connect(ins, q_from, q_pre, valid), f"inserter to {step.part}"),
                opening_from,
                None,
                assembled,
                waiting,
                step.q_hold,
                opening_h,
            )
        )
        waiting.discard(step.part)
        env = env_w
        up = need(
            mp.cartesian(ins, down[-1], np.array([0, 0, mp.lift_height(step.part)]), valid_c), f"lifting {step.part}"
        )
        segs.append(_segment("inserter", "approach", down, opening_m, None, assembled, waiting, step.q_hold, opening_h))
        segs.append(_segment("inserter", "lift", up, opening_m, step.part, assembled, waiting, step.q_hold, opening_h))
        stats["rrt_calls"] += 1
        segs.append(
            _segment(
                "inserter",
                "transfer",
                need(
                    mp.connect(ins, up[-1], step.q_insert[0], valid_c),
                    f"carrying {step.part} to its pre-insertion pose",
                ),
                opening_m,
                step.part,
                assembled,
                waiting,
                step.q_hold,
                opening_h,
            )
        )
        if not path_valid(valid_c, step.q_insert):
            raise PlanningError(
                f"motion: the insertion of {step.part} collides with the workcell ({mp.last_collision})"
            )
        segs.append(
            _segment(
                "inserter", "insert", step.q_insert, opening_m, step.part, assembled, waiting, step.q_hold, opening_h
            )
        )
        per_step.append(segs)
        assembled = assembled | {step.part}
        q_ins_prev = step.q_insert[-1]
        prev = step
    return setup, per_step, stats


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
    ref_cpu = None
    if reference:
        from planners.reference import reference_cpu_seconds

        ref_cpu = reference_cpu_seconds()
    t0, c0 = time.time(), time.process_time()
    folder, out = Path(folder), Path(out)
    name = name or (folder.parent.name if folder.name == "parts" else folder.name)
    seed_ompl(seed)
    bar = tqdm(total=5, desc=f"plan {name}", disable=not progress)
    gate: list = []
    t_parts = time.process_time()
    parts = load_parts(
        folder,
        units,
        poses=poses,
        repair=repair,
        clearance=clearance,
        cache_dir=cache_dir,
        report=gate,
        coacd_seconds=coacd_seconds,
        max_pieces=max_pieces,
    )
    t_parts = time.process_time() - t_parts
    if poses is None and (folder / "poses.json").is_file():
        poses = folder / "poses.json"
    part_names = [p.name for p in parts]
    if base is not None and base not in part_names:
        raise PlanningError(f"base part {base!r} is not one of: {', '.join(part_names)}")
    wc: Workcell = load_workcell(workcell)
    bar.update(1)
    bar.set_postfix_str("sequence")
    attempts, steps, pb = [], None, None
    t_search, c_search = time.time(), time.process_time()
    shared: dict = {}  # hulls, grasps and fixtures do not depend on the orientation: computed once
    # every orientation with N_GRASPS grasps per part, then (if none worked) with N_SPREAD more spread over each part;
    # the first grasps keep their indices, so the cached fixtures stay valid
    # first a gravity-friendly pass (no upward insertion anywhere in the sequence, every orientation), then, if it
    # finds nothing, the search in which upward insertions are only tried last at each node
    rounds = [(o, r, 0, False) for o, r in ORIENTATIONS] if gravity_pass else []
    rounds += [(o, r, 0, True) for o, r in ORIENTATIONS] + [(o, r, N_SPREAD, True) for o, r in ORIENTATIONS]
    for orient_name, rot, n_spread, upward in rounds:
        pb = AssemblyProblem(parts, wc, rot, seed, shared, n_spread, allow_upward=upward)
        if base is not None:
            pb.holder_candidates = _base_first(pb.holder_candidates, base)
        steps = pb.search(budget=budget, time_limit=time_limit, deadline=c0 + time_limit)
        attempts.append(
            {
                "orientation": orient_name,
                "extra_grasps": n_spread,
                "upward_allowed": upward,
                "evaluations": pb.stats.evaluations,
                "deepest": pb.stats.deepest,
                "failure": pb.stats.deepest_failure,
            }
        )
        if steps is not None and (base is None or _root_of(steps, part_names) == base):
            break
        steps = None
    if steps is None:
        best = max(attempts, key=lambda a: a["deepest"])
        f = best["failure"]
        raise PlanningError(
            f"{name}: no feasible assembly plan. Deepest node: {f.get('depth')} parts removed "
            f"({best['orientation']}); there, part {f.get('part')!r} failed the {f.get('check')} check: "
            f"{f.get('detail')}. Tried (orientation, extra grasps, upward insertions allowed): "
            f"{[(a['orientation'], a['extra_grasps'], a['upward_allowed']) for a in attempts]}"
        )
    t_search, c_search = time.time() - t_search, time.process_time() - c_search
    bar.update(1)
    bar.set_postfix_str("fixtures")
    root = _root_of(steps, part_names)
    first = steps[0]
    kh_root = pb.grasps[root].index(first.grasp_h)
    fixtures = {root: pb.fixture(root, kh_root)}
    for s in steps:
        fixtures[s.part] = pb.fixture(s.part, pb.grasps[s.part].index(s.grasp_m))
    # the first part's fixture nearest the holding arm, then the others in assembly order
    ordered = [fixtures[root]] + [fixtures[s.part] for s in steps]
    allv = np.concatenate(list(pb.world_verts.values()))
    lo, hi = allv.min(axis=0) - KEEP_OUT_M, allv.max(axis=0) + KEEP_OUT_M
    keep_out = (lo[0], lo[1], hi[0], hi[1])
    bar.update(1)
    bar.set_postfix_str("motions")
    t_motion, c_motion = time.time(), time.process_time()
    root_grasp = np.linalg.inv(pb.T) @ first.grasp_h_pose
    layout_failures: list[str] = []
    for variant, hands in LAYOUT_VARIANTS:  # another layout when one leaves a pick unreachable or a motion fails
        try:
            origins = layout(ordered, wc.pick_center, wc.pick_size, FIXTURE_GAP_M, keep_out, variant, hands)
            fixture_poses = {f.part: o for f, o in zip(ordered, origins, strict=True)}
            mp = MotionPlanner(pb, fixtures, fixture_poses)
            check_descents(pb, steps, mp, root, root_grasp)
            # the motions start from a fresh RNG, as from a new planner: the plan does not depend on the check
            mp.rng, mp.last_collision = np.random.default_rng(0), ""
            setup, per_step, mstats = plan_motions(pb, steps, mp, root, root_grasp, progress)
            break
        except (PlanningError, FixtureError) as exc:
            layout_failures.append(f"layout {variant}{'' if hands else ' (dense)'}: {exc}")
    else:
        raise PlanningError(f"{name}: no fixture layout gives plannable motions: " + "; ".join(layout_failures))
    t_motion, c_motion = time.time() - t_motion, time.process_time() - c_motion
    bar.update(1)
    bar.set_postfix_str("writing")
    engaged = step_engagement(parts, steps, pb.T)
    for k, (s, e) in enumerate(zip(steps, engaged, strict=True)):
        if e < PLACEMENT_M:
            warnings.warn(
                f"{name}: step {k} ({s.part}) engages {e * 1e3:.2f} mm along its insertion path (under "
                f"{PLACEMENT_M * 1e3:g} mm): a placement, not an insertion",
                PlanWarning,
                stacklevel=2,
            )
    summary = {
        "assembly": name,
        "parts": len(parts),
        "orientation": attempts[-1]["orientation"],
        "upward_insertions_allowed": attempts[-1]["upward_allowed"],
        "sequence": [root] + [s.part for s in steps],
        "steps": [
            {"part": s.part, "engaged_mm": round(e * 1e3, 2), "kind": "insertion" if e >= PLACEMENT_M else "placement"}
            for s, e in zip(steps, engaged, strict=True)
        ],
        "evaluations": sum(a["evaluations"] for a in attempts),
        "path_checks": pb.stats.path_checks,
        "stability_sims": pb.stats.stability_sims,
        "dual_arm_checks": pb.stats.dual_arm_checks,
        "rrt_calls": mstats["rrt_calls"],
        "attempts": attempts,
        "layout_variant": [variant, hands],
        "layout_failures": layout_failures,
        "seconds": {"search": round(t_search, 2), "motion": round(t_motion, 2), "total": round(time.time() - t0, 2)},
        "cpu_seconds": {
            "search": round(c_search, 2),
            "motion": round(c_motion, 2),
            "total": round(time.process_time() - c0, 2),
            "parts": round(t_parts, 2),
        },
    }
    if gate:
        summary["collision_gate"] = [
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
    # totals (and the ratio to the reference) before writing, so that plan.json records them
    summary["seconds"]["total"] = round(time.time() - t0, 2)
    summary["cpu_seconds"]["total"] = round(time.process_time() - c0, 2)
    if ref_cpu is not None:
        summary["reference_cpu_seconds"] = round(ref_cpu, 3)
        summary["reference_ratio"] = round(summary["cpu_seconds"]["total"] / ref_cpu, 2)
    write_plan_folder(
        PlannedAssembly(
            out=out,
            name=name,
            folder=folder,
            parts=parts,
            assembly_frame=pb.T,
            steps=steps,
            root=root,
            root_grasp=root_grasp,
            fixtures=fixtures,
            fixture_poses=fixture_poses,
            setup=setup,
            per_step=per_step,
            summary=summary,
            seed=seed,
            workcell=wc,
            mesh_scale=unit_scale(units),
            optional={
                "clearance_m": clearance_m(parts, clearance),
                "poses_file": None if poses is None else relpath(poses, out),
                "units_in": units,
            },
        )
    )
    bar.update(1)
    bar.close()
    return summary


class PlanWarning(UserWarning):
    """A plan that is valid but probably not what was meant (a step that only places its part)."""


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


def _base_first(fn, base: str):
    def candidates(rest, prev_held):
        order = fn(rest, prev_held)
        if base in rest:
            return [base]
        return order

    return candidates
