"""Convex collision pieces: conversion to meshes and a small, deterministic JSON file format (metres)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from manifold3d import Manifold, Mesh64, OpType

PIECES_SCHEMA_VERSION = 1


def transform_points(points: np.ndarray, matrix: np.ndarray | None) -> np.ndarray:
    """Apply a 4x4 homogeneous transform to ``(N, 3)`` points (``None`` is the identity)."""
    points = np.asarray(points, dtype=np.float64)
    if matrix is None:
        return points
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def pieces_to_trimesh(pieces: list[np.ndarray]) -> list[trimesh.Trimesh]:
    """The convex hull of each piece as a watertight triangle mesh."""
    return [trimesh.convex.convex_hull(np.asarray(p, dtype=np.float64)) for p in pieces]


def pieces_to_manifold(pieces: list[np.ndarray]) -> Manifold:
    """The union of the convex hulls of the pieces as one manifold (for volume and boolean checks).

    Each hull is Qhull's (what trimesh and the collision checks use), not ``Manifold.hull_points``: on a piece of a
    finely tessellated rounded part (1,053 points, a 60 x 33 x 10 mm slab of a filleted plate, rounded to 10 nm by
    :func:`save_pieces`) manifold3d's hull was not convex, with 657 faces that had points of the piece outside them
    by up to 19 mm, and 2.2 times the piece's volume."""
    return Manifold.batch_boolean([_hull(np.asarray(p, dtype=np.float64)) for p in pieces], OpType.Add)


def _hull(points: np.ndarray) -> Manifold:
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(points, qhull_options="Qt")
    except (QhullError, ValueError):  # flat or too few points: manifold3d's hull of them (empty or degenerate)
        return Manifold.hull_points(points)
    faces = hull.simplices.copy()
    a, b, c = (points[faces[:, k]] for k in range(3))
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), hull.equations[:, :3]) < 0
    faces[flip] = faces[flip][:, ::-1]  # outward, as Qhull's facet normals
    used, faces = np.unique(faces, return_inverse=True)
    try:
        return Manifold(Mesh64(np.ascontiguousarray(points[used]), faces.reshape(-1, 3).astype(np.uint32)))
    except Exception:  # Qhull's triangulation not a closed 2-manifold: manifold3d's hull of the extreme points
        return Manifold.hull_points(np.ascontiguousarray(points[hull.vertices]))


def save_pieces(path: str | Path, groups: dict[str, list[np.ndarray]], meta: dict[str, Any]) -> None:
    """Write named groups of convex pieces (metres) and metadata as canonical JSON (byte-identical on rebuild).

    Vertices are rounded to 10 nm, far below any clearance we use.
    """
    doc = {
        "schema_version": PIECES_SCHEMA_VERSION,
        "units": "m",
        "meta": meta,
        "groups": {
            name: [np.round(np.asarray(p, dtype=np.float64), 8).tolist() for p in pieces]
            for name, pieces in groups.items()
        },
    }
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"))
    Path(path).write_text(text + "\n")


def load_pieces(path: str | Path) -> tuple[dict[str, list[np.ndarray]], dict[str, Any]]:
    """Read a file written by :func:`save_pieces`: ``(groups, meta)``."""
    doc = json.loads(Path(path).read_text())
    if doc.get("schema_version") != PIECES_SCHEMA_VERSION:
        raise ValueError(
            f"{path}: collision pieces schema_version {doc.get('schema_version')!r}, expected {PIECES_SCHEMA_VERSION}"
        )
    groups = {name: [np.asarray(p, dtype=np.float64) for p in pieces] for name, pieces in doc["groups"].items()}
    return groups, doc["meta"]


def pieces_use_pcm(meta: dict[str, Any]) -> bool:
    """Whether the physics of a pieces file's bodies runs with PCM: its ``meta["pcm"]``, or for files written before
    that key, on unless the pieces are exact prisms (``source`` starting with "exact"; PCM on for CoACD hulls, which
    can miss contact without it, off for exact prisms: docs/physics.md)."""
    return bool(meta["pcm"]) if "pcm" in meta else not str(meta.get("source", "")).startswith("exact")
