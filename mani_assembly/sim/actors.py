"""Actors made of exact convex pieces, cooked so that PhysX does not move their vertices.

PhysX cooks convex hulls with a plane tolerance of about 0.7 mm in scene units (metres), which shrinks finely
tessellated arcs and inflates sliver pieces by up to 0.7 mm: more than our clearances. Cooking the vertices at 100x
and scaling the shape back by 0.01 keeps every vertex in place (measured: 0.0000 mm deviation, see docs/physics.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import sapien
import sapien.physx as physx
import trimesh
from mani_skill.utils.building.actor_builder import ActorBuilder

COOK_SCALE = 100.0


class PiecesActorBuilder(ActorBuilder):
    """A ManiSkill ActorBuilder that also takes convex pieces given as vertex arrays (metres)."""

    def __init__(self):
        super().__init__()
        self._convex_pieces: list[tuple[np.ndarray, physx.PhysxMaterial, float]] = []

    def add_convex_pieces(
        self,
        pieces: Sequence[np.ndarray],
        material: physx.PhysxMaterial | None = None,
        density: float = 1000.0,
    ) -> PiecesActorBuilder:
        """Add one convex collision shape per piece (``(N, 3)`` hull vertices in the actor frame, metres)."""
        material = material or physx.get_default_material()
        for piece in pieces:
            self._convex_pieces.append((np.asarray(piece, dtype=np.float32), material, float(density)))
        return self

    def add_pieces_visual(self, pieces: Sequence[np.ndarray], color: Sequence[float]) -> PiecesActorBuilder:
        """Render the convex hulls of the pieces as one flat-shaded triangle mesh of the given RGB(A) colour."""
        hulls = [trimesh.convex.convex_hull(np.asarray(p, dtype=np.float64)) for p in pieces]
        mesh = trimesh.util.concatenate(hulls)
        return self.add_mesh_visual(mesh, color)

    def add_mesh_visual(self, mesh: trimesh.Trimesh, color: Sequence[float]) -> PiecesActorBuilder:
        """Render a triangle mesh (metres, actor frame), flat shaded."""
        mesh = mesh.copy()
        mesh.unmerge_vertices()  # one normal per face corner: crisp edges
        material = sapien.render.RenderMaterial(base_color=[*color[:3], color[3] if len(color) > 3 else 1.0])
        shape = sapien.render.RenderShapeTriangleMesh(
            np.asarray(mesh.vertices, dtype=np.float32),
            np.asarray(mesh.faces, dtype=np.uint32),
            np.asarray(mesh.vertex_normals, dtype=np.float32),
            np.zeros((len(mesh.vertices), 2), dtype=np.float32),
            material,
        )
        self._procedural_shapes.append(shape)
        return self

    def build_physx_component(self, link_parent=None):
        component = super().build_physx_component(link_parent)
        for vertices, material, density in self._convex_pieces:
            shape = physx.PhysxCollisionShapeConvexMesh(
                vertices * COOK_SCALE, np.full(3, 1.0 / COOK_SCALE, dtype=np.float32), material
            )
            shape.set_collision_groups(self.collision_groups)
            shape.set_density(density)
            component.attach(shape)
        return component


def build_pieces_actor(
    scene,
    name: str,
    pieces: Sequence[np.ndarray],
    *,
    body_type: str = "dynamic",
    density: float = 1000.0,
    material: physx.PhysxMaterial | None = None,
    color: Sequence[float] = (0.7, 0.7, 0.7),
    visual_pieces: Sequence[np.ndarray] | None = None,
    visual_mesh: trimesh.Trimesh | None = None,
    initial_pose: sapien.Pose | None = None,
    scene_idxs=None,
):
    """Build a ManiSkill ``Actor`` from exact convex pieces (collision) and the same or other pieces, or a triangle
    mesh such as a printable STL (``visual_mesh``, actor frame, metres), as its visual."""
    builder = PiecesActorBuilder().set_scene(scene)
    builder.add_convex_pieces(pieces, material=material, density=density)
    if scene.can_render():
        if visual_mesh is not None:
            builder.add_mesh_visual(visual_mesh, color)
        else:
            builder.add_pieces_visual(visual_pieces if visual_pieces is not None else pieces, color)
    builder.initial_pose = initial_pose or sapien.Pose()
    if scene_idxs is not None:
        builder.set_scene_idxs(scene_idxs)
    if body_type == "dynamic":
        return builder.build(name)
    if body_type == "kinematic":
        return builder.build_kinematic(name)
    if body_type == "static":
        return builder.build_static(name)
    raise ValueError(f"body_type {body_type!r} is not one of: dynamic, kinematic, static")
