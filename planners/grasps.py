"""Antipodal grasps for the Panda gripper: trimesh ray casts, a friction-cone test, FCL hand/finger collision.

A grasp is the TCP pose (4x4) in the frame the part's mesh is given in (the assembled pose), with the finger
separation. The TCP's y axis is the closing axis (through both contacts), z the approach direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from mani_assembly.geometry.collide import Body, collides
from planners.robot import FINGER_MAX, gripper_body_in_tcp

FRICTION_MU = 0.5
MAX_WIDTH_M = 0.07
MIN_WIDTH_M = 0.003
FINGER_MARGIN_M = 0.004
"""Each finger stands this far off its contact when the gripper is checked for collision (pre-grasp opening)."""
TCP_BACKOFFS_M = (0.0, 0.006)
"""The TCP sits this far back from the contacts' midpoint along the approach (the pads are 18.5 mm tall)."""


@dataclass(frozen=True, eq=False)
class Grasp:
    pose: np.ndarray  # TCP pose in the part's (assembled) frame
    width: float  # distance between the two contacts, m
    contacts: np.ndarray  # (2, 3)

    def finger_opening(self) -> float:
        return min(FINGER_MAX, 0.5 * self.width + FINGER_MARGIN_M)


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
    p, n_p, n_q = points[ray_idx], normals[ray_idx], mesh.face_normals[tri_idx]
    chord = locs - p
    length = np.linalg.norm(chord, axis=1)
    keep = length >= 1e-9
    chord_dir = chord / np.maximum(length, 1e-12)[:, None]
    keep &= (np.einsum("ij,ij->i", -n_p, chord_dir) >= cos_cone) & (np.einsum("ij,ij->i", n_q, chord_dir) >= cos_cone)
    # closing axis along the contact normals (exact for parallel faces), not the chord
    axis = n_q - n_p
    axis /= np.maximum(np.linalg.norm(axis, axis=1), 1e-12)[:, None]
    width = np.einsum("ij,ij->i", chord, axis)
    keep &= (width >= MIN_WIDTH_M) & (width <= MAX_WIDTH_M)
    p, loc, axis, width = p[keep], locs[keep], axis[keep], width[keep]
    if len(p) == 0:
        return []
    helper = np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u, axis=1)[:, None]
    v = np.cross(axis, u)
    # axis-aligned approaches first: a boxy part then stands on a face in its fixture
    angles = 2 * np.pi * np.arange(n_angles) / n_angles
    approach = np.cos(angles)[None, :, None] * u[:, None] + np.sin(angles)[None, :, None] * v[:, None]  # (P, A, 3)
    y = np.broadcast_to(axis[:, None], approach.shape)
    z = approach - y * np.einsum("pai,pai->pa", approach, y)[..., None]
    z /= np.linalg.norm(z, axis=2)[..., None]
    x = np.cross(y, z)
    mid = 0.5 * (p + loc)
    grasps = []
    for i in range(len(p)):
        contacts = np.stack([p[i], loc[i]])
        for k in range(n_angles):
            for back in TCP_BACKOFFS_M:  # contacts at the pad centre, or nearer the fingertips
                m = np.eye(4)
                m[:3, 0], m[:3, 1], m[:3, 2] = x[i, k], y[i, k], z[i, k]
                m[:3, 3] = mid[i] - approach[i, k] * back
                grasps.append(Grasp(m, float(width[i]), contacts))
    return grasps


_GRIPPER_CACHE: dict[int, tuple] = {}


def gripper_body(grasp_pose: np.ndarray, opening: float) -> Body:
    """The hand and fingers (fingers opened ``opening`` each) posed at a TCP pose."""
    key = int(round(opening * 1e4))
    if key not in _GRIPPER_CACHE:
        _GRIPPER_CACHE[key] = gripper_body_in_tcp(key * 1e-4)
    shapes, poses = _GRIPPER_CACHE[key]
    return Body(shapes, poses).set_pose(grasp_pose)


def _round_robin(rotations: list[list[list[Grasp]]], own: Body, n_keep: int, skip: set[int]) -> list[Grasp]:
    """Up to ``n_keep`` grasps whose gripper clears ``own``: one per cell per round, each cell cycling over its
    sub-queues; grasps whose ``id`` is in ``skip`` are passed over."""
    keep: list[Grasp] = []
    hands: dict[float, Body] = {}  # one gripper body per finger opening, moved from grasp to grasp
    while rotations and len(keep) < n_keep:
        next_round = []
        for subs in rotations:
            queue = subs.pop(0)
            while queue:
                g = queue.pop(0)
                if id(g) in skip:
                    continue
                opening = g.finger_opening()
                if opening not in hands:
                    hands[opening] = gripper_body(g.pose, opening)
                if not collides(hands[opening].set_pose(g.pose).manager, own.manager):
                    keep.append(g)
                    break
            if queue:
                subs.append(queue)
            if subs:
                next_round.append(subs)
            if len(keep) >= n_keep:
                break
        rotations = next_round
    return keep


def collision_free_grasps(
    mesh: trimesh.Trimesh,
    own: Body,
    rng: np.random.Generator,
    n_keep: int = 64,
    n_points: int = 800,
    n_spread: int = 0,
    prefer=None,
) -> list[Grasp]:
    """Antipodal grasps whose hand and fingers clear the part itself, best first (closest to the part's centroid).

    ``own`` is the part's shrunk pieces at the same frame as ``mesh``. The first ``n_keep`` are spread over 8 mm
    cells of the TCP position, nearest the centroid first. Then up to ``n_spread`` more are spread over the whole
    part and over approach directions: one per 8 mm cell of the contacts' midpoint per round, each cell cycling
    over its approach directions (45-degree classes), best ``prefer(grasp)`` score first (a number, or None for
    the last; the planner scores a grasp by the fixture pocket that can expose it, so deeper is better); they
    give a long part grasps near its ends.
    """
    candidates = antipodal_candidates(mesh, rng, n_points=n_points)
    centre = np.asarray(mesh.center_mass)
    candidates.sort(key=lambda g: float(np.linalg.norm(g.pose[:3, 3] - centre)))
    # spread the kept grasps over the part: round-robin over 8 mm cells of grasp centres, nearest cells first
    cells: dict[tuple, list[Grasp]] = {}
    for g in candidates:
        cells.setdefault(tuple(np.floor(g.pose[:3, 3] / 0.008).astype(int)), []).append(g)
    keep = _round_robin([[q] for q in cells.values()], own, n_keep, set())
    if n_spread <= 0:
        return keep
    by_contacts = sorted(candidates, key=lambda g: float(np.linalg.norm(g.contacts.mean(axis=0) - centre)))
    spread: dict[tuple, dict[tuple, list[Grasp]]] = {}
    for g in by_contacts:
        cell = tuple(np.floor(g.contacts.mean(axis=0) / 0.008).astype(int))
        cls = tuple(np.round(g.pose[:3, 2] * 2.0).astype(int))
        spread.setdefault(cell, {}).setdefault(cls, []).append(g)
    rotations = []
    for classes in spread.values():
        subs = list(classes.values())
        if prefer is not None:
            score = {id(g): prefer(g) for q in subs for g in q}

            def rank(g: Grasp, score: dict = score) -> float:
                return -np.inf if score[id(g)] is None else float(score[id(g)])

            subs = [sorted(q, key=rank, reverse=True) for q in subs]  # stable: generation order among equals
            subs.sort(key=lambda q: rank(q[0]), reverse=True)  # the class with the best-scored grasp first
        rotations.append(subs)
    return keep + _round_robin(rotations, own, n_spread, {id(g) for g in keep})


def flipped(pose: np.ndarray) -> np.ndarray:
    """The same grasp with the fingers swapped (a half turn about the approach axis)."""
    return pose @ np.diag([-1.0, -1.0, 1.0, 1.0])
