"""Assembly by disassembly (ASAP-style tree search) with path, stability and dual-arm checks.

From the assembled state, a node is the set of parts still assembled. An action removes one part along a straight
line; it is kept when (1) the **path check** passes and (2) the **stability check** passes (both
:mod:`planners.problem`: the part's exact mesh swept clear of the others', the remaining parts staying put in SAPIEN,
held by the holding arm's grasp on one of them), and (3) the **dual-arm check** finds a grasp pair with both arms
reachable and collision-free (:mod:`planners.dual_arm`). Depth-first search with an evaluation budget (a count, so
the result does not depend on the machine's load; a CPU-time limit is only a safety net that raises
:class:`planners.motion.SafetyLimitError`); the reversed action list is the assembly sequence.
"""

from __future__ import annotations

import time

import numpy as np

from planners.dual_arm import DualArmCheck, GraspPair
from planners.motion import CpuDeadline, SafetyLimitError
from planners.problem import AssemblyProblem, Step
from planners.stability import MAX_MATE_DRIFT_M

APPROACH_M = 0.02
"""The pre-insertion pose is this far beyond the point where the part is wholly clear of the subassembly."""
UPWARD_Z = 0.2
"""An insertion whose direction rises more than this (z component, world) counts as upward: tried last."""
CHECK_ORDER = ("path", "stability", "dual_arm", "budget")
MAX_HOLDERS = 4
GRASP_RETRIES = 3
"""Holding grasps tried per (part, direction, holder) when the subtree below fails (backtracking over grasps)."""
SEARCH_CPU_SECONDS = 120.0
"""The search's CPU-time safety net when it is given no deadline (the planner gives it ``--time-limit``'s)."""


def search_sequence(
    problem: AssemblyProblem,
    budget: int = 400,
    deadline: CpuDeadline | None = None,
    *,
    allow_upward: bool = True,
    base: str | None = None,
) -> list[Step] | None:
    """The assembly steps in order, by depth-first search over disassembly; None if no plan was found within
    ``budget`` evaluations. The counts go to ``problem.stats``.

    ``deadline`` (None: :data:`SEARCH_CPU_SECONDS` from now) is a safety net only: passing it raises
    :class:`SafetyLimitError`, naming the limit, the evaluations done and the deepest failure so far, instead of
    returning a result that would depend on the machine's speed. ``allow_upward``: False forbids upward insertions
    (:meth:`_Search.actions`). ``base``: the part the holding arm must hold first (and so the first part)."""
    t0 = time.time()
    deadline = CpuDeadline.after(SEARCH_CPU_SECONDS) if deadline is None else deadline
    result = _Search(problem, budget, deadline, allow_upward, base)._dfs(frozenset(problem.names), None, 0)
    problem.stats.seconds = time.time() - t0
    return None if result is None else list(reversed(result))


class _Search:
    """One depth-first search over the disassembly states of ``problem``: the order it tries actions and holders
    in, the budget and the safety net, and the deepest failure it records."""

    def __init__(
        self, problem: AssemblyProblem, budget: int, deadline: CpuDeadline, allow_upward: bool, base: str | None
    ):
        self.problem = problem
        self.stats = problem.stats
        self.dual_arm = DualArmCheck(problem)
        self._budget = budget
        self._deadline = deadline
        self.allow_upward = allow_upward
        self.base = base

    def holder_candidates(self, rest: frozenset, prev_held: str | None) -> list[str]:
        """The previous holder first (no regrasp), then the lowest parts (holding the bottom is usually stable);
        only :attr:`base`, when one is named, while it is assembled."""
        if self.base is not None and self.base in rest:
            return [self.base]
        problem = self.problem
        order = sorted(rest, key=lambda n: (round(float(problem.world_verts[n][:, 2].min()), 4), -problem.volume[n], n))
        if prev_held in rest:
            order.remove(prev_held)
            order.insert(0, prev_held)
        return order[:MAX_HOLDERS]

    def removal_order(self, state: frozenset) -> list[str]:
        """Top parts first (they go in last), then the smaller ones."""
        return sorted(state, key=lambda n: (-round(float(self.problem.com[n][2]), 4), self.problem.volume[n], n))

    def actions(self, state: frozenset) -> list[tuple[str, np.ndarray]]:
        """The (part, removal direction) pairs of a node in the order tried: gravity-friendly first (every insertion
        that is not upward, part by part in :meth:`removal_order`), then the upward insertions (a removal pointing
        down by more than :data:`UPWARD_Z`), which both arms can do but a person would avoid. With
        :attr:`allow_upward` False (the planner's first, gravity-friendly pass) upward insertions are not tried."""
        pairs = [(part, d) for part in self.removal_order(state) for d in self.problem.directions(part, state - {part})]
        friendly = [p for p in pairs if p[1][2] >= -UPWARD_Z]
        return friendly if not self.allow_upward else friendly + [p for p in pairs if p[1][2] < -UPWARD_Z]

    def _check_time(self) -> None:
        if not self._deadline.passed():
            return
        f = self.stats.deepest_failure
        where = f" (deepest node {f['depth']}: {f['part']!r} failed the {f['check']} check: {f['detail']})" if f else ""
        raise SafetyLimitError(
            f"the sequence search ran past its {self._deadline.seconds:g} CPU s (a safety net; --time-limit) after "
            f"{self.stats.evaluations} of {self._budget} evaluations{where}; the evaluation budget decides the plan, "
            "so it stops rather than return another"
        )

    def _fail(self, depth: int, part: str, check: str, detail: str) -> None:
        """Remember the deepest node reached and the furthest check that failed there."""
        level = CHECK_ORDER.index(check)
        known = self.stats.deepest_failure
        if (
            depth > self.stats.deepest
            or not known
            or (depth == self.stats.deepest and level >= CHECK_ORDER.index(known["check"]))
        ):
            self.stats.deepest = depth
            self.stats.deepest_failure = {"depth": depth, "part": part, "check": check, "detail": detail}

    def _dfs(self, state: frozenset, prev: Step | None, depth: int) -> list[Step] | None:
        """The steps that assemble ``state`` (last step first), ``prev`` the step found before (the one after them),
        or None: every action of the node tried, each removal with its holders and up to :data:`GRASP_RETRIES`
        grasp pairs, or the budget spent."""
        if len(state) == 1:
            return []
        for part, removal in self.actions(state):
            rest = state - {part}
            self._check_time()
            if self.stats.evaluations >= self._budget:
                self._fail(depth, part, "budget", f"{self.stats.evaluations} evaluations")
                return None
            self.stats.evaluations += 1
            ok, length = self.problem.path_clear(part, rest, removal)
            if not ok:
                self._fail(depth, part, "path", f"blocked along {np.round(removal, 3).tolist()}")
                continue
            length += APPROACH_M
            for held in self.holder_candidates(rest, prev.held if prev else None):
                stable, info = self.problem.stable(rest, held)
                if not stable:
                    self._fail(depth, part, "stability", f"held by {held}, {info.get('falls')} falls")
                    continue
                drift, mate = self.problem.mate_drift(part, rest, held, removal)
                if drift > MAX_MATE_DRIFT_M:
                    detail = f"held by {held}, {mate} settles {drift * 1e3:.1f} mm across where {part} meets it"
                    self._fail(depth, part, "stability", detail)
                    continue
                prefer = (prev.held, self.problem.grasps[prev.held].index(prev.grasp_h)) if prev else None
                banned: set[int] = set()
                for _ in range(GRASP_RETRIES):
                    pair, reason = self.dual_arm.grasp_pair(
                        part, -removal, length, rest, held, prefer, frozenset(banned)
                    )
                    if pair is None:
                        self._fail(depth, part, "dual_arm", f"held by {held}: {reason}")
                        break
                    banned.add(pair.k_hold)
                    step = self._step(part, -removal, length, rest, held, pair, info)
                    if prev is not None and not self._regrasp_feasible(state, step, prev, depth):
                        continue
                    rest_plan = self._dfs(rest, step, depth + 1)
                    if rest_plan is not None:
                        return [step, *rest_plan]
                    if self.stats.evaluations >= self._budget:
                        return None
                if banned:
                    break  # this removal had feasible grasp pairs here; other holders rarely fix the subtree
        return None

    def _step(
        self,
        part: str,
        direction: np.ndarray,
        length: float,
        into: frozenset,
        held: str,
        pair: GraspPair,
        stability: dict,
    ) -> Step:
        """The step that a grasp pair makes."""
        grasps = self.problem.grasps
        return Step(
            part=part,
            direction=direction,
            length=length,
            into=into,
            held=held,
            grasp_m=grasps[part][pair.k_insert],
            grasp_m_pose=pair.insert_pose,
            q_insert=pair.q_insert,
            grasp_h=grasps[held][pair.k_hold],
            grasp_h_pose=pair.hold_pose,
            q_hold=pair.q_hold,
            stability=stability,
        )

    def _regrasp_feasible(self, state: frozenset, step: Step, prev: Step, depth: int) -> bool:
        """Between ``step`` and the step after it, ``prev`` (found first: the search runs backwards), the holding arm
        regrasps where their holding grasps differ while the inserting arm keeps ``step``'s part: the subassembly
        must stay put held by it, and the holding arm's next grasp must clear the inserting arm."""
        if prev.held == step.held and prev.grasp_h is step.grasp_h:
            return True
        stable, info = self.problem.stable(state, step.part)
        if not stable:
            self._fail(depth, step.part, "stability", f"regrasp while held by {step.part}: {info.get('falls')} falls")
            return False
        if not self.dual_arm.regrasp_clear(step, prev):
            detail = f"regrasp onto {prev.held}: the holding arm's next grasp hits the inserting arm"
            self._fail(depth, step.part, "dual_arm", detail)
            return False
        return True
