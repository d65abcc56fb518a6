"""The lock file, read by the tests: which installed libraries differ from requirements.lock.

The byte-identical rebuild tests hold against the lock. Under ``make test-latest`` (newest versions, no lock) a
geometry library may produce the same solids with other bytes (another vertex order or triangulation); there the
tests compare geometry instead and name the library that changed.
"""

from __future__ import annotations

import json
import re
import warnings
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest
import trimesh
from packaging.markers import Marker

REPO = Path(__file__).resolve().parents[1]
LOCK = REPO / "requirements.lock"

# the libraries whose output ends up in the shipped meshes and collision pieces
GEOMETRY_LIBRARIES = ("manifold3d", "trimesh", "numpy", "scipy", "python-fcl", "coacd")


def locked_versions(lock: Path = LOCK) -> dict[str, str]:
    """``name -> version`` of every package pinned in the lock for this interpreter and platform (its markers)."""
    pins: dict[str, str] = {}
    pattern = r"^([A-Za-z0-9_.\-]+)==([^\s;\\]+)(?: ; ([^\\]+?))? *\\?$"
    for match in re.finditer(pattern, lock.read_text(), re.MULTILINE):
        name, version, marker = match.groups()
        if marker is None or Marker(marker).evaluate():
            pins.setdefault(name.lower(), version)
    return pins


def off_lock(names: tuple[str, ...] = GEOMETRY_LIBRARIES) -> dict[str, tuple[str, str]]:
    """``name -> (installed, locked)`` for the libraries whose installed version is not the locked one."""
    pins = locked_versions()
    changed = {}
    for name in names:
        installed = metadata.version(name)
        if pins.get(name) != installed:
            changed[name] = (installed, pins.get(name, "not locked"))
    return changed


def _piece_volumes(path: Path) -> dict[str, tuple[int, float]]:
    groups = json.loads(path.read_text())["groups"]
    return {
        name: (len(pieces), sum(trimesh.convex.convex_hull(np.asarray(p)).volume for p in pieces))
        for name, pieces in groups.items()
    }


def _vertex_order_free(pieces_json: bytes) -> bytes:
    """A pieces file with each piece's vertices sorted: the file's content up to the order of a convex point set.

    Measured: on the same locked wheels, the beams pin (a 32-gon from sin/cos) is triangulated from another start
    vertex on an AVX-512 EPYC than on the machine that built the shipped file: the same 64 vertices, to the 10 nm
    the file keeps, in a rotated order. A piece is the convex hull of its points, so that order carries nothing.
    """
    doc = json.loads(pieces_json)
    doc["groups"] = {name: [sorted(map(tuple, piece)) for piece in pieces] for name, pieces in doc["groups"].items()}
    return json.dumps(doc, sort_keys=True).encode()


def assert_rebuild_matches(shipped: Path, rebuilt: Path, rel_paths: list[str]) -> None:
    """Byte-identical against the lock (a pieces file up to the order of each piece's vertices); off the lock, the
    same geometry (volumes, piece counts within 25 %).

    Off the lock, other files (a manifest: gate numbers and piece counts) may differ; the warning names them.
    """
    changed = off_lock()
    if not changed:
        for rel in rel_paths:
            new, old = (rebuilt / rel).read_bytes(), (shipped / rel).read_bytes()
            if new != old and rel.endswith(".json") and "groups" in json.loads(old):
                new, old = _vertex_order_free(new), _vertex_order_free(old)
            assert new == old, f"{rel} differs from the shipped file"
        return
    libraries = ", ".join(f"{n} {v} (lock {lk})" for n, (v, lk) in changed.items())
    differ = [rel for rel in rel_paths if (rebuilt / rel).read_bytes() != (shipped / rel).read_bytes()]
    if differ:
        warnings.warn(
            f"off the lock ({libraries}): {len(differ)} rebuilt files differ in bytes: {differ[:4]}", stacklevel=2
        )
    for rel in differ:
        if rel.endswith(".json") and "groups" in json.loads((shipped / rel).read_text()):
            old, new = _piece_volumes(shipped / rel), _piece_volumes(rebuilt / rel)
            assert old.keys() == new.keys(), rel
            for name, (count, volume) in old.items():
                new_count, new_volume = new[name]
                assert new_volume == pytest.approx(volume, rel=1e-4), (rel, name, libraries)
                assert abs(new_count - count) <= 0.25 * count + 1, (rel, name, count, new_count, libraries)
        elif rel.endswith(".obj"):
            old = trimesh.load(shipped / rel, force="mesh", process=False)
            new = trimesh.load(rebuilt / rel, force="mesh", process=False)
            assert new.is_watertight, (rel, libraries)
            assert abs(new.volume - old.volume) <= 1e-4 * abs(old.volume), (rel, libraries)
            assert np.allclose(new.bounds, old.bounds, atol=1e-6), (rel, libraries)
