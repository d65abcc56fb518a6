"""Stability check: does a subassembly stay put under gravity when one of its parts is held? (SAPIEN PhysX)

The held part is kinematic (the gripper's grasp is taken as rigid), every other part is a dynamic body of its exact
convex pieces, cooked at 100x so PhysX does not move their vertices. Parts settle within their joint play; a part
that is not held by geometry and friction falls. "Stays put" means: every vertex moved at most
:data:`MAX_SETTLE_M` in total and at most :data:`MAX_LATE_MOTION_M` over the last part of the simulation.

A subassembly that stays put can still settle away from where the next part mates with it: :func:`mate_drift` measures
how far the settled parts moved, across the insertion direction, where the moving part meets them (at most
:data:`MAX_MATE_DRIFT_M`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from mani_assembly.plans import rotation_angle
from mani_assembly.sim.settings import CONTACT_OFFSET, FRICTION

if TYPE_CHECKING:
    import sapien

SIM_FREQ = 250

COOK_SCALE = 100.0
MAX_SETTLE_M = 0.01
MAX_LATE_MOTION_M = 0.0005
SIM_SECONDS = 0.4
LATE_SECONDS = 0.15
# the settled subassembly's drift across the insertion direction where the moving part meets it. Measured (issue 26):
# the exported stool's stretcher, hanging in leg_front_left's 0.5 mm-clearance bore, drifts 4.57 mm at the far end
# that leg_front_right goes onto, whose bore rim then lands on the stretcher's end face (its whole rollout stuck at
# 1.6 mm deep); the drone's arms, drifting 1.15-1.21 mm where the props go on, assemble whole (shipped and exported);
# the toy car's wheels 0.54 mm, every other shipped step 0.18 mm or less
MAX_MATE_DRIFT_M = 0.002
MATE_REACH_M = 0.001  # a settled part's vertices within this of the moving part's bounding box are at the mate


@dataclass(frozen=True)
class StabilityResult:
    stable: bool
    displacement_m: dict[str, float]  # largest vertex displacement per free part over the whole simulation
    late_motion_m: dict[str, float]  # and over the last LATE_SECONDS
    turned_deg: dict[str, float] = field(default_factory=dict)  # how far each free part turned, start to end
    settled: dict[str, np.ndarray] = field(default_factory=dict)  # each free part's motion (4x4, world), start to end

    @property
    def worst(self) -> str | None:
        bad = [k for k in self.displacement_m if not self._ok(k)]
        return max(bad, key=lambda k: self.displacement_m[k]) if bad else None

    def _ok(self, name: str) -> bool:
        return self.displacement_m[name] <= MAX_SETTLE_M and self.late_motion_m[name] <= MAX_LATE_MOTION_M


def use_pcm(sources: Sequence[str]) -> bool:
    """PCM for an assembly whose every part has CoACD pieces (``pieces_source`` per part); off as soon as one part has
    exact pieces: with an exact many-piece body in the scene (the bracket example's 102-piece plate with CoACD pins)
    PCM ejects the pins from their holes (measured: 150-300 mm in 0.4 s; without PCM they settle by 0.3 mm)."""
    return bool(sources) and all("coacd" in s for s in sources)


def _configure(pcm: bool) -> None:
    """PCM off for exact prisms (with PCM on, 5-part stacks of 80-piece bodies explode at 250-2000 Hz: measured on
    the plumber's block and the drone); PCM on for CoACD hulls, which otherwise can miss contact (docs/physics.md)."""
    import sapien.physx as physx

    physx.set_shape_config(contact_offset=CONTACT_OFFSET, rest_offset=0.0)
    physx.set_scene_config(enable_tgs=True, enable_pcm=pcm)
    physx.set_default_material(FRICTION, FRICTION, 0.0)


def build_body(scene: sapien.Scene, pieces: Sequence[np.ndarray], kinematic: bool, density: float) -> sapien.Entity:
    """A rigid body of convex pieces (metres, world frame at identity pose), cooked at 100x."""
    import sapien
    import sapien.physx as physx

    entity = sapien.Entity()
    body = physx.PhysxRigidDynamicComponent()
    material = physx.get_default_material()
    for piece in pieces:
        shape = physx.PhysxCollisionShapeConvexMesh(
            np.asarray(piece, dtype=np.float32) * COOK_SCALE, np.full(3, 1.0 / COOK_SCALE, dtype=np.float32), material
        )
        shape.set_density(density)
        body.attach(shape)
    body.kinematic = kinematic
    entity.add_component(body)
    entity.set_pose(sapien.Pose())
    scene.add_entity(entity)
    return entity


def simulate_held(
    pieces: Mapping[str, Sequence[np.ndarray]],
    held: str | None,
    density: float = 1200.0,
    seconds: float = SIM_SECONDS,
    extra_static: Sequence[Sequence[np.ndarray]] = (),
    pcm: bool = False,
) -> StabilityResult:
    """Simulate the parts (world frame, gravity -z) with ``held`` kinematic; measure how far each free part moved.

    SAPIEN is imported here, not at module level, so that planning commands that never simulate stay light.
    """
    import sapien

    _configure(pcm)
    # physics only: the default scene also makes a render system, 14 ms per scene and nothing the check reads (the
    # simulated poses are bit for bit the same without it)
    scene = sapien.Scene([sapien.physx.PhysxCpuSystem()])
    scene.set_timestep(1.0 / SIM_FREQ)
    for static in extra_static:
        build_body(scene, static, kinematic=True, density=density)
    entities = {name: build_body(scene, p, kinematic=(name == held), density=density) for name, p in pieces.items()}
    corners = {name: np.concatenate(p) for name, p in pieces.items() if name != held}
    steps = int(round(seconds * SIM_FREQ))
    late = steps - int(round(LATE_SECONDS * SIM_FREQ))
    mid_pose: dict[str, np.ndarray] = {}
    for k in range(steps):
        scene.step()
        if k == max(0, late - 1):
            mid_pose = {n: entities[n].pose.to_transformation_matrix() for n in corners}
    disp, late_motion, turned, settled = {}, {}, {}, {}
    for name, verts in corners.items():
        end = settled[name] = entities[name].pose.to_transformation_matrix()
        turned[name] = float(np.degrees(rotation_angle(end)))
        moved = verts @ end[:3, :3].T + end[:3, 3]
        mid = verts @ mid_pose[name][:3, :3].T + mid_pose[name][:3, 3]
        disp[name] = float(np.linalg.norm(moved - verts, axis=1).max())
        late_motion[name] = float(np.linalg.norm(moved - mid, axis=1).max())
    result = StabilityResult(True, disp, late_motion)
    return StabilityResult(result.worst is None, disp, late_motion, turned, settled)


def mate_drift(
    pieces: Mapping[str, Sequence[np.ndarray]],
    moving: Sequence[np.ndarray],
    direction: Sequence[float],
    settled: Mapping[str, np.ndarray],
) -> tuple[float, str | None]:
    """How far the settled free parts moved across ``direction`` (the insertion direction) where the moving part meets
    them: over each part's vertices within :data:`MATE_REACH_M` of the moving part's bounding box (``moving``: its
    pieces at its assembled pose; everything in the world frame of :func:`simulate_held`, ``settled`` its
    :attr:`StabilityResult.settled`). Returns the largest drift (m) and the part that drifts it (None if none is
    near)."""
    box = np.concatenate([np.asarray(q, dtype=np.float64) for q in moving])
    lo, hi = box.min(axis=0) - MATE_REACH_M, box.max(axis=0) + MATE_REACH_M
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    worst, who = 0.0, None
    for name, motion in settled.items():
        v = np.concatenate([np.asarray(q, dtype=np.float64) for q in pieces[name]])
        v = v[np.all((v >= lo) & (v <= hi), axis=1)]
        if not len(v):
            continue
        dv = v @ motion[:3, :3].T + motion[:3, 3] - v
        across = float(np.linalg.norm(dv - np.outer(dv @ d, d), axis=1).max())
        if across > worst:
            worst, who = across, name
    return worst, who
