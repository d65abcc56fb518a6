"""Is an arm's configuration valid against the scene a motion is planned in, and how far is it from what it must keep
clear of: the test every RRT-connect state, straight line and path of :mod:`planners.motions` goes through.
"""

from __future__ import annotations

import numpy as np

from mani_assembly.geometry.collide import collides, distance, farther_than, group_manager, rigid_inverse
from planners.robot import PandaArm


def mover_pairs(arm: PandaArm, q: np.ndarray, opening: float, carried, g_inv, targets: list) -> list[tuple]:
    """The (mover, kept-from) manager pairs of a transit's clearance at ``q``: ``arm`` posed there with its fingers
    ``opening`` apart, and the body it carries (``carried``, or None; ``g_inv`` the inverse of its grasp) posed in its
    hand, each against each manager of ``targets``. The planner's :class:`StateCheck` and the plan check
    (:mod:`planners.check`) measure the clearance on these pairs."""
    arm.set_config(q, opening)
    movers = [arm.manager]
    if carried is not None:
        movers.append(carried.set_pose(arm.fk(q) @ g_inv).manager)
    return [(a, b) for a in movers for b in targets]


class StateCheck:
    """Is a configuration of ``arm`` valid against a scene (``env``: named groups of bodies, ``other``: the other
    arm, its joints and finger opening; ``carried``: the part in the hand and the grasp), and how far is it from what
    the other arm holds. Built by :meth:`planners.motions.MotionPlanner.validity` (``planner``: its scene, and where
    a collision's name is left)."""

    def __init__(self, planner, arm: PandaArm, opening: float, env, other, carried):
        self.planner, self.arm, self.opening, self.env, self.other = planner, arm, opening, env, other
        bodies = [b for _, group in env for b in group]
        self.merged = group_manager(bodies)
        # the clearance is kept from the assembled parts and the parts waiting in their fixtures, measured to their
        # physics pieces (a sixth of the cost of the exact meshes' on the drone)
        held = [n for n, body in planner.problem.bodies.items() if any(body is b for b in bodies)]
        waiting = [w for w in planner.waiting_bodies.values() if any(w is b for b in bodies)]
        kept = [planner.assembled_hulls[n] for n in held] + waiting
        self.kept_from = group_manager(kept) if kept else None
        self.carried_body = planner.problem.cad_bodies[carried[0]] if carried else None
        self.carried_hulls = planner.part_hulls[carried[0]] if carried else None
        self.carried_name = carried[0] if carried else None
        self.g_inv = rigid_inverse(carried[1]) if carried else None
        self._other_q = None if other is None else other[0].full_q(other[1], other[2])
        # the answers so far, by configuration (and clearance asked): the scene does not move while a motion is
        # planned, and RRT-connect's shortcuts and the path checks after it ask again for states it has checked
        # (the drone: 14 % of the checks)
        self._valid: dict[bytes, bool] = {}
        self._clear: dict[tuple[bytes, float], bool] = {}

    def _other_manager(self):
        return None if self.other is None else self.other[0].set_full_config(self._other_q).manager

    def _name_hit(self, manager, who: str) -> None:
        for what, bodies in self.env:
            if collides(manager, group_manager(bodies)):
                self.planner.last_collision = f"{who} vs {what}"
                return
        self.planner.last_collision = f"{who} vs the other arm"

    def __call__(self, q: np.ndarray, diagnose: bool = True) -> bool:
        key = np.asarray(q, dtype=np.float64).tobytes()
        known = self._valid.get(key)
        if known or (known is False and not diagnose):  # a repeat, unless a collision must be named again
            return known
        self._valid[key] = valid = self._check(q, diagnose)
        return valid

    def _check(self, q: np.ndarray, diagnose: bool) -> bool:
        arm = self.arm
        if not arm.within_limits(q):
            if diagnose:
                self.planner.last_collision = f"{arm.name} outside its joint limits"
            return False
        other_mgr = self._other_manager()
        arm.set_config(q, self.opening)
        if collides(arm.manager, self.merged) or (other_mgr is not None and collides(arm.manager, other_mgr)):
            if diagnose:
                self._name_hit(arm.manager, arm.name)
            return False
        if self.carried_body is not None:
            self.carried_body.set_pose(arm.fk(q) @ self.g_inv)
            hit = collides(self.carried_body.manager, self.merged) or (
                other_mgr is not None and collides(self.carried_body.manager, other_mgr)
            )
            if hit:
                if diagnose:
                    self._name_hit(self.carried_body.manager, f"carried {self.carried_name}")
                return False
        return True

    def clearance(self, q: np.ndarray) -> float:
        """The distance (m) from the arm at ``q``, and the part it carries, to the other arm, the assembled parts and
        the parts waiting in their fixtures (inf when there are none)."""
        pairs = self._kept_pairs(q)
        return min((distance(a, b) for a, b in pairs), default=float("inf"))

    def clear_by(self, q: np.ndarray, need: float) -> bool:
        """Whether :meth:`clearance` at ``q`` is at least ``need``, found without computing it (a fraction of the
        cost when the arm is far from everything, as it mostly is: :func:`farther_than`)."""
        key = (np.asarray(q, dtype=np.float64).tobytes(), need)
        known = self._clear.get(key)
        if known is None:
            self._clear[key] = known = all(farther_than(a, b, need) for a, b in self._kept_pairs(q))
        return known

    def _kept_pairs(self, q: np.ndarray) -> list[tuple]:
        """The (mover, kept-from) manager pairs at ``q``: the arm and the part it carries, posed there, against the
        other arm and the assembled and waiting parts."""
        targets = [m for m in (self._other_manager(), self.kept_from) if m is not None]
        return mover_pairs(self.arm, q, self.opening, self.carried_hulls, self.g_inv, targets)
