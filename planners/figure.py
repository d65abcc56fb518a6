"""A picture of a plan: the assembly with its sequence and insertion directions, and the fixtures in the pick area.

``python -m planners.figure <plan-dir> <out.png>`` (matplotlib, Agg; reads the plan through the plan reader only).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import trimesh

from mani_assembly.plans import load_plan, pose_to_matrix

COLORS = ("#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860", "#da8bc3", "#8c8c8c", "#ccb974")


def _mesh(path: Path, scale: float, pose: np.ndarray) -> trimesh.Trimesh:
    mesh = trimesh.load(path, force="mesh", process=False)
    mesh.apply_scale(scale)
    mesh.apply_transform(pose)
    return mesh


def plan_figure(plan_dir: str | Path, out: str | Path, dpi: int = 110) -> Path:
    """Write a two-panel PNG: left, the assembled parts (3D) with one arrow per step along its insertion direction,
    numbered in assembly order; right, a top view of the fixtures (outlines) with each part resting in its pocket."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plan = load_plan(plan_dir)
    color = {p.name: COLORS[k % len(COLORS)] for k, p in enumerate(plan.parts)}
    fig = plt.figure(figsize=(10, 4.4))
    _draw_assembly(fig.add_subplot(1, 2, 1, projection="3d"), plan, color)
    _draw_fixtures(fig.add_subplot(1, 2, 2), plan, color)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def _draw_assembly(ax, plan, color: dict[str, str]) -> None:
    """The assembled parts (mm, in a cube around them), one arrow per step along its insertion direction to where its
    part ends up, numbered in assembly order, and the sequence as the title."""
    from matplotlib.patches import Patch
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for p in plan.parts:
        mesh = _mesh(p.mesh, p.mesh_scale, pose_to_matrix(p.assembled_pose))
        mesh = mesh.simplify_quadric_decimation(face_count=400) if len(mesh.faces) > 400 else mesh
        ax.add_collection3d(
            Poly3DCollection(mesh.vertices[mesh.faces] * 1e3, facecolor=color[p.name], edgecolor="none", alpha=0.55)
        )
        lo, hi = np.minimum(lo, mesh.bounds[0] * 1e3), np.maximum(hi, mesh.bounds[1] * 1e3)
    span = float((hi - lo).max())
    for s in plan.steps:
        mesh = _mesh(plan.part(s.moving).mesh, plan.part(s.moving).mesh_scale, pose_to_matrix(s.insertion_path[-1]))
        tip = mesh.bounds.mean(axis=0) * 1e3
        d = np.asarray(s.insertion_direction)
        tail = tip - d * 0.3 * span
        ax.quiver(*tail, *(tip - tail), color="k", arrow_length_ratio=0.25, linewidth=1.5)
        ax.text(*tail, f"{s.index + 1}", fontsize=11, weight="bold")
    centre = 0.5 * (lo + hi)
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
        setter(c - 0.5 * span, c + 0.5 * span)
    ax.set_box_aspect((1, 1, 1))
    ax.legend(
        handles=[Patch(color=color[p.name], label=p.name) for p in plan.parts],
        fontsize=7,
        loc="upper left",
        frameon=False,
    )
    ax.set_xlabel("x mm")
    ax.set_ylabel("y mm")
    ax.set_zlabel("z mm")
    order = [plan.first_part] + [f"{s.moving} ({_dir(s.insertion_direction)})" for s in plan.steps]
    ax.set_title(f"{plan.name}: first {order[0]}, then\n" + ", ".join(order[1:]), fontsize=8)


def _draw_fixtures(ax, plan, color: dict[str, str]) -> None:
    """Top view (mm, world): each fixture's outline, its part's outline resting in it, and the part's name."""
    for f in plan.fixtures:
        block = _mesh(f.stl, 1.0, pose_to_matrix(f.pose))
        xy = block.vertices[:, :2] * 1e3
        ring = xy[_hull_order(xy)]
        ax.fill(ring[:, 0], ring[:, 1], facecolor="#eeeeee", edgecolor="#555555", linewidth=0.8)
        part = plan.part(f.part)
        mesh = _mesh(part.mesh, part.mesh_scale, pose_to_matrix(f.part_pose))
        top = mesh.vertices[:, :2] * 1e3
        outline = top[_hull_order(top)]
        ax.fill(outline[:, 0], outline[:, 1], facecolor=color[f.part], alpha=0.8, edgecolor="none")
        c = block.bounds.mean(axis=0)[:2] * 1e3
        ax.text(c[0], block.bounds[1][1] * 1e3 + 4, f.part, fontsize=7, ha="center", va="bottom")
    ax.set_aspect("equal")
    ax.set_xlabel("x mm (world)")
    ax.set_ylabel("y mm")
    ax.set_title("printable fixtures in the pick area (top view)", fontsize=8)


def _hull_order(points: np.ndarray) -> np.ndarray:
    from scipy.spatial import ConvexHull

    return ConvexHull(points).vertices


def _dir(d: np.ndarray) -> str:
    names = {(0, 0, -1): "down", (0, 0, 1): "up", (1, 0, 0): "+x", (-1, 0, 0): "-x", (0, 1, 0): "+y", (0, -1, 0): "-y"}
    d = np.asarray(d, dtype=np.float64)
    key = tuple(int(v) for v in np.round(d))
    if np.allclose(d, key, atol=1e-3) and key in names:
        return names[key]
    return "along (" + ", ".join(f"{v:.2f}" for v in d) + ")"


if __name__ == "__main__":
    print(plan_figure(sys.argv[1], sys.argv[2]))
