"""Joint-space motion: RRT-connect (OMPL 2 Python bindings) with FCL collision checks, then shortcut + smoothing.

A state is valid when it is within the joint limits and the arm's links (posed by pinocchio FK), plus whatever it
carries, clear the environment (table, fixtures, parts, the other arm). OMPL's global RNG is seeded once per process
(:func:`seed_ompl`), so a plan is reproducible when each assembly is planned in a fresh process.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from planners.robot import ARM_DOF, PandaArm

_SEEDED: list[int] = []
RESOLUTION = 0.02
"""Joint-space step (rad, largest joint change) at which every path is checked, by the planner and by
``mani-assembly plan check`` alike: both check the same configurations (:func:`path_states`)."""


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
    time_limit: float = 2.0,
    resolution: float = RESOLUTION,
    max_checks: int | None = None,
) -> list[np.ndarray] | None:
    """A collision-free joint path from ``start`` to ``goal`` (both must be valid), shortcut; None if none found.

    ``resolution`` is the joint-space step (rad) at which edges are checked, here and in OMPL. The search stops after
    ``max_checks`` state validity checks (if given) or ``time_limit`` wall seconds, whichever comes first: a budget
    in checks does not depend on how loaded the machine is, so with OMPL's seeded RNG the result is reproducible.
    """
    from ompl import base as ob
    from ompl import geometric as og

    start, goal = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
    if not (valid(start) and valid(goal)):
        return None
    if segment_valid(valid, start, goal, resolution):
        return [start, goal]
    space = ob.RealVectorStateSpace(ARM_DOF)
    bounds = ob.RealVectorBounds(ARM_DOF)
    for i in range(ARM_DOF):
        bounds.setLow(i, float(arm.lower[i]))
        bounds.setHigh(i, float(arm.upper[i]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    checks = [0]

    def counted(state) -> bool:
        checks[0] += 1
        return valid(np.array([state[i] for i in range(ARM_DOF)]))

    setup.setStateValidityChecker(counted)
    info = setup.getSpaceInformation()
    extent = float(np.linalg.norm(arm.upper - arm.lower))
    info.setStateValidityCheckingResolution(resolution / extent)
    s, g = space.allocState(), space.allocState()
    for i in range(ARM_DOF):
        s[i], g[i] = float(start[i]), float(goal[i])
    setup.setStartAndGoalStates(s, g)
    setup.setPlanner(og.RRTConnect(info))
    deadline = time.time() + time_limit
    limit = float("inf") if max_checks is None else max_checks
    status = setup.solve(ob.PlannerTerminationCondition(lambda: checks[0] >= limit or time.time() > deadline))
    if not setup.haveExactSolutionPath() or "Exact" not in str(status):
        return None
    if max_checks is None:
        setup.simplifySolution()
    else:  # simplify (shortcut + smooth) on a budget of checks too: a quarter of the search's
        end = checks[0] + max(1000, max_checks // 4)
        setup.simplifySolution(ob.PlannerTerminationCondition(lambda: checks[0] >= end or time.time() > deadline))
    solution = setup.getSolutionPath()
    path = [np.array([solution.getState(k)[i] for i in range(ARM_DOF)]) for k in range(solution.getStateCount())]
    path = shortcut(path, valid, rng, resolution)
    # OMPL checked its edges at its own sample points; keep the path only if the plan check's samples pass too
    return path if path_valid(valid, path, resolution) else None
