"""The clearance ladder's penetration measure: how deep one body's exact convex pieces reach into the other's.

The surface of each body is sampled (its hull vertices, and points every ``EDGE_SAMPLE_SPACING`` along its hull
edges) and every sample is tested against the other body's pieces, in true poses.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull

EDGE_SAMPLE_SPACING = 0.002  # m


class PenetrationProbe:
    """Deepest point of the peg inside the board or of the board inside the peg, from their exact convex pieces."""

    def __init__(self, peg_pieces: list[np.ndarray], board_pieces: list[np.ndarray]):
        self.peg_points = _surface_samples(peg_pieces)
        self.board_points = _surface_samples(board_pieces)
        self.peg_planes = [ConvexHull(p).equations for p in peg_pieces]
        self.board_planes = [ConvexHull(p).equations for p in board_pieces]

    def __call__(self, peg_in_board: np.ndarray) -> float:
        """Penetration (m) for the peg pose in the board frame, a 4x4 matrix."""
        rot, trans = peg_in_board[:3, :3], peg_in_board[:3, 3]
        peg_pts = self.peg_points @ rot.T + trans
        board_pts = (self.board_points - trans) @ rot
        return max(_depth_inside(peg_pts, self.board_planes), _depth_inside(board_pts, self.peg_planes))


def _surface_samples(pieces: list[np.ndarray]) -> np.ndarray:
    """Hull vertices plus points every ``EDGE_SAMPLE_SPACING`` along every hull edge."""
    out = []
    for piece in pieces:
        hull = ConvexHull(piece)
        out.append(piece[hull.vertices])
        edges = {
            tuple(sorted((int(a), int(b))))
            for s in hull.simplices
            for a, b in ((s[0], s[1]), (s[1], s[2]), (s[2], s[0]))
        }
        for a, b in edges:
            n = int(np.linalg.norm(piece[b] - piece[a]) / EDGE_SAMPLE_SPACING)
            if n > 0:
                t = np.linspace(0.0, 1.0, n + 2)[1:-1, None]
                out.append(piece[a] * (1 - t) + piece[b] * t)
    return np.unique(np.round(np.concatenate(out), 9), axis=0)


def _depth_inside(points: np.ndarray, planes: list[np.ndarray]) -> float:
    """Largest depth of any point inside any convex piece given by its hull equations (n.x + d <= 0 inside)."""
    best = 0.0
    for eq in planes:
        signed = points @ eq[:, :3].T + eq[:, 3]
        depth = -signed.max(axis=1)
        best = max(best, float(depth.max()))
    return best
