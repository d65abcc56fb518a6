"""Joint-space motion: RRT-connect (OMPL 2 Python bindings) with FCL collision checks, then shortcut + smoothing.

A state is valid when it is within the joint limits and the arm's links (posed by pinocchio FK), plus whatever it
carries, clear the environment (table, fixtures, parts, the other arm). OMPL's global RNG is seeded once per process
(:func:`seed_ompl`), so a plan is reproducible when each assembly is planned in a fresh process.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from planners.robot import ARM_DOF, PandaArm

_SEEDED: list[int] = []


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


def rrt_connect(
    arm: PandaArm,
    start: np.ndarray,
    goal: np.ndarray,
    valid: Callable[[np.ndarray], bool],
    rng: np.random.Generator,
    time_limit: float = 2.0,
    resolution: float = 0.02,
) -> list[np.ndarray] | None:
    """A collision-free joint path from ``start`` to ``goal`` (both must be valid), shortcut; None if none found.

    ``resolution`` is the joint-space step (rad) at which edges are checked, here and in OMPL.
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
    setup.setStateValidityChecker(lambda s: valid(np.array([s[i] for i in range(ARM_DOF)])))
    info = setup.getSpaceInformation()
    extent = float(np.linalg.norm(arm.upper - arm.lower))
    info.setStateValidityCheckingResolution(resolution / extent)
    s, g = space.allocState(), space.allocState()
    for i in range(ARM_DOF):
        s[i], g[i] = float(start[i]), float(goal[i])
    setup.setStartAndGoalStates(s, g)
    setup.setPlanner(og.RRTConnect(info))
    status = setup.solve(time_limit)
    if not setup.haveExactSolutionPath() or "Exact" not in str(status):
        return None
    setup.simplifySolution()
    solution = setup.getSolutionPath()
    path = [np.array([solution.getState(k)[i] for i in range(ARM_DOF)]) for k in range(solution.getStateCount())]
    return shortcut(path, valid, rng, resolution)
