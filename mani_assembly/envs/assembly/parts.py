"""The parts of ``Assembly-v1``: modelled once per env, built in every scene, laid in their fixtures at every reset.

A seeded reset rebuilds the scene (``AssemblyEnv.reset``), so what every build needs of the parts is computed once, in
:class:`PartModels`: the actor frames, the pieces in them and the densities that give the plan's masses (289 hulls for
the drone); the visual meshes are read on the first build that renders.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import sapien
import torch
import trimesh
from mani_skill.utils.structs.pose import Pose

from mani_assembly.envs.assembly_step import PART_COLORS
from mani_assembly.envs.insertion.sampling import quat_from_matrix
from mani_assembly.frames import matrix_pose, pose_matrix
from mani_assembly.plans.steps import part_actor_frames
from mani_assembly.sim.actors import build_pieces_actor
from mani_assembly.sim.attach import set_gravity
from mani_assembly.sim.fixtures import part_actor_pieces


@dataclass
class PartModels:
    """Each part of a plan as the scene builds it, by name: its actor frame in its CAD frame (``frame_in_cad``), its
    collision pieces in that actor frame, the density (kg/m^3) that gives it the plan's mass, and its visual mesh in
    the actor frame, read from disk on the first scene build that renders."""

    frame_in_cad: dict[str, np.ndarray]
    pieces: dict[str, list[np.ndarray]]
    density: dict[str, float]
    visual_meshes: dict[str, trimesh.Trimesh] = field(default_factory=dict)

    @classmethod
    def load(cls, plan, part_pieces: dict[str, list[np.ndarray]], preset: str) -> PartModels:
        """The models of ``plan``'s parts from their collision pieces in their CAD frames (``load_part_pieces``)."""
        frame_in_cad = part_actor_frames(plan, part_pieces, preset)
        pieces, density = part_actor_pieces(plan, part_pieces, frame_in_cad)
        return cls(frame_in_cad, pieces, density)

    def visual_mesh(self, part) -> trimesh.Trimesh:
        """The part's visual mesh in its actor frame."""
        if part.name not in self.visual_meshes:
            mesh = trimesh.load(part.mesh, force="mesh")
            mesh.apply_scale(part.mesh_scale)
            mesh.apply_transform(np.linalg.inv(self.frame_in_cad[part.name]))
            self.visual_meshes[part.name] = mesh
        return self.visual_meshes[part.name]


def build_part_actors(scene, plan, models: PartModels) -> dict:
    """Every part of ``plan`` as a dynamic actor of ``scene``, by name, built 2 m below the table (a reset lays it in
    its fixture)."""
    return {
        part.name: build_pieces_actor(
            scene,
            f"part_{part.name}",
            models.pieces[part.name],
            density=models.density[part.name],
            color=PART_COLORS[k % len(PART_COLORS)],
            visual_mesh=models.visual_mesh(part) if scene.can_render() else None,
            initial_pose=sapien.Pose(p=[0.0, 0.0, -2.0]),
        )
        for k, part in enumerate(plan.parts)
    }


def lay_in_fixtures(
    actors: dict, plan, workcell, models: PartModels, miss_grasp: str | None = None
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every part at rest in its fixture, under gravity and still; returns each one's resting position and quaternion
    (what the transit watch measures a knock against). ``miss_grasp``: a part's name, laid instead in the table's far
    corner, so that its grasp misses (tests)."""
    rest_pq = {}
    moved = {miss_grasp} if miss_grasp is not None else set()
    for fixture in plan.fixtures:
        m = pose_matrix(fixture.part_pose) @ models.frame_in_cad[fixture.part]
        if fixture.part in moved:
            m = m.copy()
            m[:2, 3] = workcell.table_center[:2] + 0.5 * workcell.table_size[:2] - 0.15
            m[2, 3] -= float(fixture.size_m[2]) - fixture.pocket_depth_m
        rest_pq[fixture.part] = (m[:3, 3].copy(), quat_from_matrix(m[:3, :3]))
        actor = actors[fixture.part]
        set_gravity(actor, True)
        actor.set_pose(Pose.create(torch.as_tensor(matrix_pose(m), dtype=torch.float32)[None]))
        actor.set_linear_velocity(torch.zeros((1, 3)))
        actor.set_angular_velocity(torch.zeros((1, 3)))
    if moved - set(actors):
        raise ValueError(f"miss_grasp {sorted(moved)} is not a part of {plan.name!r}: {', '.join(actors)}")
    return rest_pq
