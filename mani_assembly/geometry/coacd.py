"""CoACD for general meshes (a user's own CAD), never with its preprocess/remesh step, always through the gate.

CoACD's remesh preprocessing closes tight holes (measured: it intrudes into a 1 mm clearance), so it is always off
here; the mesh must already be watertight. The hulls then go through :func:`check_pieces` (volume within tolerance,
nothing degenerate), and callers check clearances with :func:`check_clearance`.
"""

from __future__ import annotations

import logging

import numpy as np
import trimesh

from mani_assembly.geometry.verify import GeometryError, check_pieces


def coacd_pieces(
    name: str,
    mesh: trimesh.Trimesh,
    threshold: float = 0.02,
    seed: int = 0,
    volume_tolerance: float = 0.05,
    max_convex_hull: int = -1,
) -> list[np.ndarray]:
    """Convex hull vertex arrays of a watertight ``mesh`` (its units) from CoACD, checked by the gate.

    Raises :class:`GeometryError` naming ``name`` if the mesh is not watertight or the hulls fail the gate.
    """
    import coacd

    if not mesh.is_watertight:
        raise GeometryError(f"{name}: mesh is not watertight; CoACD runs without remeshing and needs a closed mesh")
    coacd.set_log_level("error")
    logging.getLogger("coacd").setLevel(logging.ERROR)
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)),
        threshold=threshold,
        max_convex_hull=max_convex_hull,
        preprocess_mode="off",
        seed=seed,
    )
    pieces = [np.asarray(v, dtype=np.float64) for v, _ in parts]
    check_pieces(name, pieces, float(mesh.volume), volume_tolerance=volume_tolerance)
    return pieces
