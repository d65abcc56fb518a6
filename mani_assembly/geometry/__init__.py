"""Geometry for assets: exact convex decomposition of extrusions, verification of collision pieces, piece I/O.

Everything here is a small pure function on arrays or meshes. Convex pieces are ``(N, 3)`` float arrays of hull
vertices; units are whatever the caller uses (profiles are drawn in millimetres, data files are in metres).
"""

from mani_assembly.geometry.decompose import convex_decomposition_2d, extrude_convex_2d, extrude_region
from mani_assembly.geometry.errors import GeometryError
from mani_assembly.geometry.pieces import (
    load_pieces,
    pieces_to_manifold,
    pieces_to_trimesh,
    pieces_use_pcm,
    save_pieces,
    transform_points,
)
from mani_assembly.geometry.verify import (
    PieceDistance,
    check_clearance,
    check_pieces,
    min_distance,
)

__all__ = [
    "GeometryError",
    "PieceDistance",
    "check_clearance",
    "check_pieces",
    "convex_decomposition_2d",
    "extrude_convex_2d",
    "extrude_region",
    "load_pieces",
    "min_distance",
    "pieces_to_manifold",
    "pieces_to_trimesh",
    "pieces_use_pcm",
    "save_pieces",
    "transform_points",
]
