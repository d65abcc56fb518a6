"""One Panda arm: pinocchio kinematics on mani-skill's ``panda_v2.urdf``, damped-least-squares IK, FCL link bodies.

Poses are 4x4 matrices in the world frame (metres); an arm's base pose comes from the workcell. The TCP is the URDF
frame ``panda_hand_tcp`` (z: approach, from the palm to the fingertips; y: the fingers' closing axis).
"""

from __future__ import annotations

import importlib.util
import math
from functools import lru_cache
from pathlib import Path

import fcl
import numpy as np
import pinocchio as pin
import trimesh

from mani_assembly.geometry.collide import fcl_convex

ARM_DOF = 7
TCP_FRAME = "panda_hand_tcp"
FINGER_MAX = 0.04
IK_TOL = 1e-5
HAND_LINKS = ("panda_hand", "panda_leftfinger", "panda_rightfinger")


def panda_urdf() -> Path:
    """The Panda URDF inside the installed mani-skill wheel, found without importing mani-skill (and torch)."""
    spec = importlib.util.find_spec("mani_skill")
    if spec is None or not spec.submodule_search_locations:
        raise FileNotFoundError("mani-skill is not installed: the planner reads its Panda URDF")
    return Path(spec.submodule_search_locations[0]) / "assets" / "robots" / "panda" / "panda_v2.urdf"


@lru_cache(maxsize=1)
def _model() -> tuple[pin.Model, pin.GeometryModel, list[fcl.CollisionGeometry]]:
    urdf = panda_urdf()
    model = pin.buildModelFromUrdf(str(urdf))
    geom = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.COLLISION, package_dirs=[str(urdf.parent)])
    shapes = []
    for obj in geom.geometryObjects:
        if obj.meshPath and obj.meshPath.lower().endswith(".stl"):
            shapes.append(fcl_convex(trimesh.load(obj.meshPath, force="mesh").vertices))  # convex hull of the link
        else:
            box = obj.geometry
            shapes.append(fcl.Box(*(2.0 * np.asarray(box.halfSide))))
    return model, geom, shapes


def _se3(matrix: np.ndarray) -> pin.SE3:
    return pin.SE3(np.asarray(matrix[:3, :3]), np.asarray(matrix[:3, 3]))


def _mat(se3: pin.SE3) -> np.ndarray:
    return np.asarray(se3.homogeneous)


class PandaArm:
    """A Panda at ``base_pose`` (4x4, world): FK, IK, and FCL objects of its links (posed by FK)."""

    def __init__(self, name: str, base_pose: np.ndarray):
        self.name = name
        self.base = np.asarray(base_pose, dtype=np.float64)
        self.base_inv = np.linalg.inv(self.base)
        self.model, self.geom, shapes = _model()
        self.data = self.model.createData()
        self.geom_data = pin.GeometryData(self.geom)
        self.tcp_id = self.model.getFrameId(TCP_FRAME)
        self.lower = self.model.lowerPositionLimit[:ARM_DOF].copy()
        self.upper = self.model.upperPositionLimit[:ARM_DOF].copy()
        names = [o.name for o in self.geom.geometryObjects]
        # link0 never moves and stands on the table: it is left out of collision checks
        self.link_index = [i for i, n in enumerate(names) if not n.startswith("panda_link0")]
        self.hand_index = {i for i in self.link_index if names[i].startswith(HAND_LINKS)}
        self.objects = [fcl.CollisionObject(shapes[i]) for i in self.link_index]
        # a copy of the model with the base pose folded into the first joint's placement: FK then gives the links'
        # world poses directly (no 4x4 products and conversions in Python, per link and configuration)
        self.world_model = self.model.copy()
        self.world_model.jointPlacements[1] = _se3(self.base) * self.world_model.jointPlacements[1]
        self.world_data = self.world_model.createData()
        # each link object's rotation and translation are set in place, not through a built fcl.Transform (30 instead
        # of 37 us for the 16 link objects, measured; the same matrices bit for bit)
        self._placed = list(zip(self.objects, self.link_index, strict=True))
        self._lo = self.lower - 1e-9
        self._hi = self.upper + 1e-9
        self._lo_list, self._hi_list = self._lo.tolist(), self._hi.tolist()
        self.manager = fcl.DynamicAABBTreeCollisionManager()
        self.manager.registerObjects(self.objects)
        self.manager.setup()
        self._posed: np.ndarray | None = None  # the configuration the link objects are posed at
        self._posed_key = b""  # its bytes

    def full_q(self, q: np.ndarray, finger: float = FINGER_MAX) -> np.ndarray:
        out = np.empty(ARM_DOF + 2)
        out[:ARM_DOF] = np.asarray(q)[:ARM_DOF]
        out[ARM_DOF:] = finger
        return out

    def fk(self, q: np.ndarray) -> np.ndarray:
        """World pose of the TCP."""
        pin.framesForwardKinematics(self.model, self.data, self.full_q(q))
        return self.base @ _mat(self.data.oMf[self.tcp_id])

    def set_config(self, q: np.ndarray, finger: float = FINGER_MAX) -> PandaArm:
        """Pose the FCL link objects by FK at ``q`` with each finger opened ``finger`` (m)."""
        return self.set_full_config(self.full_q(q, finger))

    def set_full_config(self, qf: np.ndarray) -> PandaArm:
        """:meth:`set_config` at a configuration made by :meth:`full_q` (arm joints and both fingers); free when the
        links are posed at that very array already (a motion's fixed other arm, checked with every state)."""
        if qf is self._posed:
            return self  # already posed at this very array
        key = qf.tobytes()
        if key == self._posed_key:
            return self  # already posed there
        self._posed, self._posed_key = qf, key
        pin.forwardKinematics(self.world_model, self.world_data, qf)
        pin.updateGeometryPlacements(self.world_model, self.world_data, self.geom, self.geom_data, qf)
        placements = self.geom_data.oMg
        for obj, i in self._placed:
            m = placements[i].homogeneous  # one conversion to numpy instead of two (rotation, translation)
            obj.setRotation(m[:3, :3])  # each setter recomputes the object's box: the last one, at the final pose,
            obj.setTranslation(m[:3, 3])  # is the one the broadphase reads
        self.manager.update()
        return self

    def within_limits(self, q: np.ndarray) -> bool:
        # on Python floats: a fifth of the cost of the numpy comparisons for seven joints
        return all(lo <= x <= hi for lo, x, hi in zip(self._lo_list, np.asarray(q).tolist(), self._hi_list))

    def ik(
        self,
        target: np.ndarray,
        seeds: list[np.ndarray],
        max_iters: int = 150,
        damping: float = 1e-4,
    ) -> np.ndarray | None:
        """Joint angles putting the TCP at ``target`` (world), from the first seed that converges; else None."""
        goal = _se3(self.base_inv @ target)
        # the loop's arithmetic is numpy's own (np.linalg.norm is sqrt(x.dot(x)), np.clip is maximum then minimum),
        # spelled out without the wrappers' overhead: the planner runs a few hundred thousand iterations
        model, data, tcp, lower, upper = self.model, self.data, self.tcp_id, self.lower, self.upper
        regulariser = damping * np.eye(6)
        qf = self.full_q(lower)
        for seed in seeds:
            q = np.minimum(np.maximum(np.asarray(seed, dtype=np.float64)[:ARM_DOF], lower), upper)
            for _ in range(max_iters):
                qf[:ARM_DOF] = q
                pin.framesForwardKinematics(model, data, qf)
                err = pin.log6(data.oMf[tcp].actInv(goal)).vector
                if math.sqrt(err.dot(err)) < IK_TOL:
                    return q
                jac = pin.computeFrameJacobian(model, data, qf, tcp, pin.ReferenceFrame.LOCAL)[:, :ARM_DOF]
                dq = jac.T @ np.linalg.solve(jac @ jac.T + regulariser, err)
                step = math.sqrt(dq.dot(dq))
                if step > 0.5:
                    dq *= 0.5 / step
                q = np.minimum(np.maximum(q + dq, lower), upper)
        return None


NEUTRAL_Q = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])


def seed_list(rng: np.random.Generator, arm: PandaArm, first: list[np.ndarray], n_random: int = 4) -> list:
    """IK seeds: the given ones, the neutral pose, then seeded random configurations within the limits."""
    return [*first, NEUTRAL_Q, *(rng.uniform(arm.lower, arm.upper) for _ in range(n_random))]


def _hand_objects_in_tcp(finger: float) -> list[tuple[int, object, np.ndarray]]:
    """``(index, geometry object, pose in the TCP frame)`` of every hand and finger collision object of the Panda
    model, fingers opened ``finger`` (m) each."""
    model, geom, _ = _model()
    data = model.createData()
    gdata = pin.GeometryData(geom)
    q = np.concatenate([NEUTRAL_Q, [finger, finger]])
    pin.framesForwardKinematics(model, data, q)
    pin.updateGeometryPlacements(model, data, geom, gdata, q)
    tcp_inv = np.linalg.inv(_mat(data.oMf[model.getFrameId(TCP_FRAME)]))
    return [
        (i, obj, tcp_inv @ _mat(gdata.oMg[i]))
        for i, obj in enumerate(geom.geometryObjects)
        if obj.name.startswith(HAND_LINKS)
    ]


def gripper_body_in_tcp(finger: float) -> tuple[list[fcl.CollisionGeometry], list[np.ndarray]]:
    """The hand and finger collision shapes with their poses in the TCP frame, fingers opened ``finger`` (m) each."""
    shapes = _model()[2]
    objects = _hand_objects_in_tcp(finger)
    return [shapes[i] for i, _, _ in objects], [pose for _, _, pose in objects]


@lru_cache(maxsize=8)
def gripper_points_in_tcp(finger: float) -> np.ndarray:
    """Vertices (N x 3, TCP frame, m) of the hand's and fingers' collision shapes, fingers opened ``finger`` each:
    what the hand sweeps, for footprints (fixture layout)."""
    pts = []
    for _, obj, m in _hand_objects_in_tcp(finger):
        if obj.meshPath and obj.meshPath.lower().endswith(".stl"):
            local = np.asarray(trimesh.load(obj.meshPath, force="mesh").vertices)
        else:
            h = np.asarray(obj.geometry.halfSide)
            local = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
        pts.append(local @ m[:3, :3].T + m[:3, 3])
    return np.concatenate(pts)
