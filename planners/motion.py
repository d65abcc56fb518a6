"""Joint-space motion: RRT-connect (OMPL 2 Python bindings) with FCL collision checks, then shortcut + smoothing.

A state is valid when it is within the joint limits and the arm's links (posed by pinocchio FK), plus whatever it
carries, clear the environment (table, fixtures, parts, the other arm). OMPL's global RNG is seeded once per process
(:func:`seed_ompl`), so a plan is reproducible when each assembly is planned in a fresh process. Every budget that can
change a path is a count of state checks; a CPU-time limit is only a safety net, and it raises
:class:`SafetyLimitError` rather than return another path.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planners.robot import ARM_DOF, PandaArm

_SEEDED: list[int] = []
RRT_CHECKS = 40_000
"""State validity checks one RRT-connect call may spend searching (a quarter of that again, at least 1,000, for the
simplification): the budget that decides the path, the same on a quiet and on a loaded machine."""
RRT_CPU_SECONDS = 300.0
"""Safety net for one RRT-connect call, in CPU seconds of this process (about 30 x what 40,000 checks cost here): if
it runs out first, :class:`SafetyLimitError` is raised; it never ends a search early with another answer."""
RESOLUTION = 0.02
"""Joint-space step (rad, largest joint change) at which every path is checked, by the planner and by
``mani-assembly plan check`` alike: both check the same configurations (:func:`path_states`)."""


TRANSIT_CLEARANCE_M = 0.01
"""The distance an RRT-connect transit keeps from what the other arm holds (that arm, and the assembled parts in its
hand), away from its two ends: in the simulator those stand a few mm from where the plan puts them (the holding arm's
grasp settles, the inserting arm stops where the compliant insertion left it). Without it the shortcut pulled the toy
car's first transfer to 0.9 mm of the chassis, and the simulated finger hit it with 83 N."""
NEAR_END_RAD = 0.2
"""Within this largest joint change of a transit's start or goal (a pre-grasp, a pre-insertion, a release, all a few
mm from what they reach for), a state keeps only :data:`END_CLEARANCE_FRACTION` of the distance that end has."""
END_CLEARANCE_FRACTION = 0.5
"""Near an end, the fraction of that end's own distance a transit keeps (never more than the clearance): the gamepad's
second transfer, with nothing asked of it there, cut to 0.8 mm of the bottom shell on its way to a pre-insertion
10.6 mm off it, and the simulated finger hit the shell with 39 N. The fraction is of the end's distance, not of the
clearance: with half the clearance (5 mm) asked near a pre-insertion 22.8 mm off the base, the plumber block's cap
transfer dipped to 7.1 mm of it, and in the simulator, where the base sat 3.5 mm higher and 1.2 deg turned in the
holding hand as its grasp closed, the cap hit the base with 34 N."""
CLEARANCE_SLOPE_M_PER_RAD = 0.05
"""Beyond :data:`NEAR_END_RAD` the kept distance grows by this much per radian to :data:`TRANSIT_CLEARANCE_M`."""


def required_clearance(
    q: np.ndarray,
    start: np.ndarray,
    goal: np.ndarray,
    at_start: float,
    at_goal: float,
    clearance: float = TRANSIT_CLEARANCE_M,
) -> float:
    """The distance (m) a transit state ``q`` from ``start`` to ``goal`` must keep from what the other arm holds and
    the parts waiting in their fixtures (``at_start``, ``at_goal``: the distances the ends have): ``clearance`` away
    from both ends, a ramp down to :data:`END_CLEARANCE_FRACTION` of an end's own distance (at most ``clearance``)
    near it."""

    qs = np.asarray(q).tolist()  # seven joints: Python floats cost a third of numpy's small-array calls

    def near(end: np.ndarray, at_end: float) -> float:
        joint_change = max(abs(a - b) for a, b in zip(qs, np.asarray(end).tolist()))
        ramp = CLEARANCE_SLOPE_M_PER_RAD * (joint_change - NEAR_END_RAD)
        return max(min(END_CLEARANCE_FRACTION * at_end, clearance), ramp)

    return min(clearance, near(start, at_start), near(goal, at_goal))


class SafetyLimitError(RuntimeError):
    """A CPU-time safety net ran out before the counted budget it guards (state checks, evaluations): the planner
    stops with this error instead of returning a result that would depend on the machine's speed or load."""


@dataclass(frozen=True)
class CpuDeadline:
    """A CPU-time safety net: the :func:`time.process_time` ``at`` which it runs out, and the ``seconds`` it allows,
    which only the error names."""

    at: float
    seconds: float

    @classmethod
    def after(cls, seconds: float, start: float | None = None) -> CpuDeadline:
        """``seconds`` CPU seconds of this process from ``start`` (a :func:`time.process_time`; None: now)."""
        return cls((time.process_time() if start is None else start) + seconds, seconds)

    def passed(self) -> bool:
        return time.process_time() > self.at


def seed_ompl(seed: int) -> None:
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    if not _SEEDED:
        ou.RNG.setSeed(int(seed))
        _SEEDED.append(int(seed))


def interpolate(a: np.ndarray, b: np.ndarray, max_step: float) -> list[np.ndarray]:
    n = max(1, int(np.ceil(np.abs(b - a).max() / max_step)))
    return [a + (b - a) * (k / n) for k in range(1, n + 1)]


def segment_valid(valid: Callable[[np.ndarray], bool], a: np.ndarray, b: np.ndarray, max_step: float) -> bool:
    return all(valid(q) for q in interpolate(a, b, max_step))


def shortcut(
    path: list[np.ndarray],
    valid: Callable[[np.ndarray], bool],
    rng: np.random.Generator,
    max_step: float,
    tries: int = 40,
) -> list[np.ndarray]:
    """Random shortcutting: replace a sub-path by a straight joint-space segment when that segment is valid."""
    path = [np.asarray(q) for q in path]
    for _ in range(tries):
        if len(path) < 3:
            break
        i, j = sorted(rng.choice(len(path), 2, replace=False))
        if j - i < 2:
            continue
        if segment_valid(valid, path[i], path[j], max_step):
            path = path[: i + 1] + path[j:]
    return path


def densify(path: list[np.ndarray], max_step: float) -> list[np.ndarray]:
    out = [np.asarray(path[0])]
    for a, b in zip(path[:-1], path[1:], strict=True):
        out += interpolate(np.asarray(a), np.asarray(b), max_step)
    return out


def path_states(path: list[np.ndarray], max_step: float = RESOLUTION) -> list[np.ndarray]:
    """The configurations a path is checked at: its waypoints as written to the plan (rounded to 1e-9 rad) and
    straight-line joint interpolation between them at ``max_step``."""
    qs = [np.round(np.asarray(q, dtype=np.float64), 9) + 0.0 for q in path]
    return densify(qs, max_step) if len(qs) > 1 else qs


def path_valid(valid: Callable[[np.ndarray], bool], path: list[np.ndarray], max_step: float = RESOLUTION) -> bool:
    """Is every configuration of :func:`path_states` valid?"""
    return all(valid(q) for q in path_states(path, max_step))


def rrt_connect(
    arm: PandaArm,
    start: np.ndarray,
    goal: np.ndarray,
    valid: Callable[[np.ndarray], bool],
    rng: np.random.Generator,
    max_checks: int = RRT_CHECKS,
    resolution: float = RESOLUTION,
    cpu_limit: float = RRT_CPU_SECONDS,
) -> list[np.ndarray] | None:
    """A collision-free joint path from ``start`` to ``goal`` (both must be valid), shortcut; None if none found.

    ``resolution`` is the joint-space step (rad) at which edges are checked, here and in OMPL. The search stops after
    ``max_checks`` state validity checks, the simplification after a quarter of that again (at least 1,000): budgets
    that do not depend on how loaded the machine is, so with OMPL's seeded RNG the result is reproducible.
    ``cpu_limit`` (CPU seconds of this process) is a safety net: reaching it raises :class:`SafetyLimitError`.
    """
    start, goal = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
    if not (valid(start) and valid(goal)):
        return None
    if segment_valid(valid, start, goal, resolution):
        return [start, goal]
    budget = _CheckBudget(arm.name, max_checks)
    setup = _rrt_setup(arm, start, goal, budget.checker(valid), resolution)
    budget.deadline = CpuDeadline.after(cpu_limit)
    status = setup.solve(budget.stop_at(max_checks))
    budget.raise_if_over()
    if not setup.haveExactSolutionPath() or "Exact" not in str(status):
        return None
    setup.simplifySolution(budget.stop_at(budget.checks + max(1000, max_checks // 4)))  # shortcut + smooth, counted too
    budget.raise_if_over()
    solution = setup.getSolutionPath()
    path = [np.array([solution.getState(k)[i] for i in range(ARM_DOF)]) for k in range(solution.getStateCount())]
    path = shortcut(path, valid, rng, resolution)
    # OMPL checked its edges at its own sample points; keep the path only if the plan check's samples pass too
    return path if path_valid(valid, path, resolution) else None


def _rrt_setup(
    arm: PandaArm, start: np.ndarray, goal: np.ndarray, checker: Callable[[object], bool], resolution: float
):
    """OMPL's RRT-connect from ``start`` to ``goal`` within the arm's joint limits, its states checked by
    ``checker`` and its edges every ``resolution`` rad."""
    from ompl import base as ob
    from ompl import geometric as og

    space = ob.RealVectorStateSpace(ARM_DOF)
    bounds = ob.RealVectorBounds(ARM_DOF)
    for i in range(ARM_DOF):
        bounds.setLow(i, float(arm.lower[i]))
        bounds.setHigh(i, float(arm.upper[i]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    setup.setStateValidityChecker(checker)
    info = setup.getSpaceInformation()
    extent = float(np.linalg.norm(arm.upper - arm.lower))
    info.setStateValidityCheckingResolution(resolution / extent)
    s, g = space.allocState(), space.allocState()
    for i in range(ARM_DOF):
        s[i], g[i] = float(start[i]), float(goal[i])
    setup.setStartAndGoalStates(s, g)  # OMPL keeps copies of the two states
    setup.setPlanner(og.RRTConnect(info))
    return setup


@dataclass
class _CheckBudget:
    """The state validity checks one RRT-connect call has made, which decide when its search and its simplification
    stop, and the CPU safety net (``deadline``) that stops them if the checks do not come first."""

    arm: str
    max_checks: int
    checks: int = 0
    deadline: CpuDeadline | None = None
    over: bool = False  # the deadline passed before the checks ran out

    def checker(self, valid: Callable[[np.ndarray], bool]) -> Callable[[object], bool]:
        """``valid`` on an OMPL state, counted."""

        def counted(state) -> bool:
            self.checks += 1
            return valid(np.array([state[i] for i in range(ARM_DOF)]))

        return counted

    def stop_at(self, limit: int):
        """OMPL's termination condition: ``limit`` checks made in all, or the deadline passed."""
        from ompl import base as ob

        def done() -> bool:
            if self.checks >= limit:
                return True
            if self.deadline.passed():
                self.over = True
                return True
            return False

        return ob.PlannerTerminationCondition(done)

    def raise_if_over(self) -> None:
        if self.over:
            raise SafetyLimitError(
                f"RRT-connect for {self.arm} ran past its safety limit of {self.deadline.seconds:g} CPU s after "
                f"{self.checks} state checks (budget {self.max_checks}); the checks decide the path, so it stops "
                "rather than return another"
            )
