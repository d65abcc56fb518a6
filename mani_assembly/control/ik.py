"""Inverse kinematics of one arm on pinocchio: damped least squares with full Newton steps, joint limits enforced.

Why not ManiSkill's ``pd_ee_pose``: on the CPU it calls SAPIEN's Python IK loop (step size 0.1, up to 100 numpy
iterations, ~10 ms per control step, three quarters of a Panda step here), and it ignores joint limits. This solver
runs pinocchio's C++ kinematics, converges in a handful of iterations from the current configuration, and projects
every iterate into the joint limits, so its answers are always feasible targets for ``pd_joint_pos``.

Each solve runs numpy's BLAS on one thread (:func:`single_threaded_blas`): its 6x6 systems are far too small to
share, and waking OpenBLAS's second thread for each of them cost about 1 ms per call on a loaded 2-core machine (two
thirds of a Panda control step), for bit-identical answers.
"""

from __future__ import annotations

import ctypes
import os
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pinocchio as pin


@lru_cache(maxsize=1)
def _openblas_thread_controls() -> list[tuple]:
    """``(get, set)`` thread-count functions of every OpenBLAS loaded in this process (numpy's), found through
    ``/proc/self/maps``; empty where there is none or no such file (another BLAS, another OS): then nothing changes."""
    try:
        with open("/proc/self/maps") as maps:
            paths = sorted({line.split()[-1] for line in maps if "openblas" in line.rsplit("/", 1)[-1].lower()})
    except OSError:
        return []
    controls = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)  # the copy already loaded, not a new one
        except OSError:
            continue
        for suffix in ("64_", ""):
            get = getattr(lib, f"openblas_get_num_threads{suffix}", None)
            set_ = getattr(lib, f"openblas_set_num_threads{suffix}", None)
            if get is not None and set_ is not None:
                get.restype, set_.argtypes = ctypes.c_int, [ctypes.c_int]
                controls.append((get, set_))
                break
    return controls


@contextmanager
def single_threaded_blas():
    """Run the block with numpy's OpenBLAS on one thread, and restore its thread count after."""
    controls = _openblas_thread_controls()
    before = [get() for get, _ in controls]
    for _, set_ in controls:
        set_(1)
    try:
        yield
    finally:
        for (_, set_), n in zip(controls, before):
            set_(n)


@dataclass(frozen=True)
class IKResult:
    q: np.ndarray  # arm joint positions (rad), in the order of the joint names given to :class:`ArmIK`
    position_error: float  # m
    rotation_error: float  # rad
    iterations: int


class ArmIK:
    """IK of the frame ``ee_link`` of a URDF arm over ``joint_names`` (the other joints stay at zero).

    Targets are 4x4 poses of ``ee_link`` in the URDF's root frame (the robot base).
    """

    def __init__(
        self,
        urdf_path: str | Path,
        ee_link: str,
        joint_names: list[str],
        damping: float = 1e-6,
        max_iterations: int = 30,
        tolerance: float = 1e-7,
    ):
        self.model = pin.buildModelFromUrdf(str(urdf_path))
        self.data = self.model.createData()
        if not self.model.existFrame(ee_link):
            raise ValueError(f"{urdf_path}: no frame named {ee_link!r}")
        self.frame = self.model.getFrameId(ee_link)
        missing = [n for n in joint_names if not self.model.existJointName(n)]
        if missing:
            raise ValueError(f"{urdf_path}: no joints named {missing}")
        joints = [self.model.joints[self.model.getJointId(n)] for n in joint_names]
        self.idx_q = np.array([j.idx_q for j in joints])
        self.idx_v = np.array([j.idx_v for j in joints])
        self.lower = self.model.lowerPositionLimit[self.idx_q].copy()
        self.upper = self.model.upperPositionLimit[self.idx_q].copy()
        self.damping, self.max_iterations, self.tolerance = damping, max_iterations, tolerance
        self._damping_eye = np.eye(6) * damping

    def fk(self, q: np.ndarray) -> np.ndarray:
        """Pose (4x4, base frame) of ``ee_link`` at arm joint positions ``q``."""
        full = pin.neutral(self.model)
        full[self.idx_q] = q
        pin.framesForwardKinematics(self.model, self.data, full)
        return np.asarray(self.data.oMf[self.frame].homogeneous)

    def solve(self, target: np.ndarray, q0: np.ndarray) -> IKResult:
        """Joint positions within the limits putting ``ee_link`` as close to ``target`` as the search gets from ``q0``.

        Minimizes the SE(3) log error with damped least squares on the local-frame Jacobian; each iterate is
        clipped to the joint limits. Always returns its best iterate; check the errors to judge it.
        """
        with single_threaded_blas():
            return self._solve(target, q0)

    def _solve(self, target: np.ndarray, q0: np.ndarray) -> IKResult:
        goal = pin.SE3(np.asarray(target[:3, :3], dtype=np.float64), np.asarray(target[:3, 3], dtype=np.float64))
        full = pin.neutral(self.model)
        full[self.idx_q] = np.clip(np.asarray(q0, dtype=np.float64), self.lower, self.upper)
        eye = self._damping_eye
        best_q, best_err, best = full[self.idx_q].copy(), np.inf, np.zeros(6)
        iterations = 0
        for iterations in range(1, self.max_iterations + 1):  # noqa: B007  (reported below)
            pin.framesForwardKinematics(self.model, self.data, full)
            err = pin.log6(self.data.oMf[self.frame].actInv(goal)).vector
            size = float(err @ err)
            if size < best_err:
                best_q, best_err, best = full[self.idx_q].copy(), size, err
            if size < self.tolerance**2:
                break
            jac = pin.computeFrameJacobian(self.model, self.data, full, self.frame, pin.LOCAL)[:, self.idx_v]
            dq = jac.T @ np.linalg.solve(jac @ jac.T + eye, err)
            full[self.idx_q] = np.clip(full[self.idx_q] + dq, self.lower, self.upper)
        return IKResult(best_q, float(np.linalg.norm(best[:3])), float(np.linalg.norm(best[3:])), iterations)
