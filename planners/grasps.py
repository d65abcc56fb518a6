"""Antipodal grasps for the Panda gripper: trimesh ray casts, a friction-cone test, FCL hand/finger collision.

A grasp is the TCP pose (4x4) in the frame the part's mesh is given in (the assembled pose), with the finger
separation. The TCP's y axis is the closing axis (through both contacts), z the approach direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from planners.collide import Body, collides
from planners.robot import FINGER_MAX, gripper_body_in_tcp

FRICTION_MU = 0.5
MAX_WIDTH_M = 0.07
MIN_WIDTH_M = 0.003
FINGER_MARGIN_M = 0.004
TCP_BACKOFFS_M = (0.0, 0.006)
"""The TCP sits this far back from the contacts' midpoint along the approach (the pads are 18.5 mm tall)."""
"""Each finger stands this far off its contact when the gripper is checked for collision (pre-grasp opening)."""


@dataclass(frozen=True, eq=False)
class Grasp:
    pose: np.ndarray  # TCP pose in the part's (assembled) frame
    width: float  # distance between the two contacts, m
    contacts: np.ndarray  # (2, 3)

    def finger_opening(self) -> float:
        return min(FINGER_MAX, 0.5 * self.width + FINGER_MARGIN_M)


def _frame(center: np.ndarray, closing: np.ndarray, approach: np.ndarray) -> np.ndarray:
    y = closing / np.linalg.norm(closing)
    z = approach - y * (approach @ y)
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    m = np.eye(4)
    m[:3, :3] = np.column_stack([x, y, z])
    m[:3, 3] = center
    return m


def antipodal_candidates(
    mesh: trimesh.Trimesh,
    rng: np.random.Generator,
    n_points: int = 400,
    n_angles: int = 8,
    mu: float = FRICTION_MU,
) -> list[Grasp]:
    """Antipodal contact pairs inside the friction cone, each with ``n_angles`` approach directions about the axis."""
    points, faces = trimesh.sample.sample_surface(mesh, n_points, seed=int(rng.integers(2**31)))
    normals = mesh.face_normals[faces]
    origins = points - normals * 1e-6
    locs, ray_idx, tri_idx = mesh.ray.intersects_location(origins, -normals, multiple_hits=False)
    cos_cone = np.cos(np.arctan(mu))
    grasps = []
    for loc, r, t in zip(locs, ray_idx, tri_idx, strict=True):
        p, n_p, n_q = points[r], normals[r], mesh.face_normals[t]
        chord = loc - p
        if np.linalg.norm(chord) < 1e-9:
            continue
        chord_dir = chord / np.linalg.norm(chord)
        if -n_p @ chord_dir < cos_cone or n_q @ chord_dir < cos_cone:
            continue
        # closing axis along the contact normals (exact for parallel faces), not the chord
        axis = n_q - n_p
        axis /= np.linalg.norm(axis)
        width = float(chord @ axis)
        if not MIN_WIDTH_M <= width <= MAX_WIDTH_M:
            continue
        helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = np.cross(axis, helper)
        u /= np.linalg.norm(u)
        v = np.cross(axis, u)
        phase = 0.0  # axis-aligned approaches first: a boxy part then stands on a face in its fixture
        for k in range(n_angles):
            a = phase + 2 * np.pi * k / n_angles
            approach = np.cos(a) * u + np.sin(a) * v
            for back in TCP_BACKOFFS_M:  # contacts at the pad centre, or nearer the fingertips
                centre = 0.5 * (p + loc) - approach * back
                grasps.append(Grasp(_frame(centre, axis, approach), width, np.stack([p, loc])))
    return grasps


_GRIPPER_CACHE: dict[int, tuple] = {}


def gripper_body(grasp_pose: np.ndarray, opening: float) -> Body:
    """The hand and fingers (fingers opened ``opening`` each) posed at a TCP pose."""
    key = int(round(opening * 1e4))
    if key not in _GRIPPER_CACHE:
        _GRIPPER_CACHE[key] = gripper_body_in_tcp(key * 1e-4)
    shapes, poses = _GRIPPER_CACHE[key]
    return Body(shapes, poses).set_pose(grasp_pose)


def collision_free_grasps(
    mesh: trimesh.Trimesh,
    own: Body,
    rng: np.random.Generator,
    n_keep: int = 64,
    n_points: int = 800,
) -> list[Grasp]:
    """Antipodal grasps whose hand and fingers clear the part itself, best first (closest to the part's centroid).

    ``own`` is the part's shrunk pieces at the same frame as ``mesh``.
    """
    candidates = antipodal_candidates(mesh, rng, n_points=n_points)
    centre = np.asarray(mesh.center_mass)
    candidates.sort(key=lambda g: float(np.linalg.norm(g.pose[:3, 3] - centre)))
    # spread the kept grasps over the part: round-robin over 8 mm cells of grasp centres, nearest cells first
    cells: dict[tuple, list[Grasp]] = {}
    for g in candidates:
        cells.setdefault(tuple(np.floor(g.pose[:3, 3] / 0.008).astype(int)), []).append(g)
    queues = list(cells.values())
    keep: list[Grasp] = []
    while queues and len(keep) < n_keep:
        next_round = []
        for queue in queues:
            while queue:
                g = queue.pop(0)
                if not collides(gripper_body(g.pose, g.finger_opening()).manager, own.manager):
                    keep.append(g)
                    break
            if queue:
                next_round.append(queue)
            if len(keep) >= n_keep:
                break
        queues = next_round
    return keep


def flipped(pose: np.ndarray) -> np.ndarray:
    """The same grasp with the fingers swapped (a half turn about the approach axis)."""
    return pose @ np.diag([-1.0, -1.0, 1.0, 1.0])
