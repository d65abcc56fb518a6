"""The external wrench on a body from PhysX contacts, for admittance control.

CPU: the contact impulses of the last physics step, summed per point into a force and a torque about a reference
point (the tool centre point), divided by the step. GPU: PhysX's net contact force of the body (no torque, which the
batched API does not report).
"""

from __future__ import annotations

import numpy as np
import torch


def contact_wrench(scene, actor, reference: torch.Tensor, dt: float, ignore: frozenset = frozenset()) -> torch.Tensor:
    """``(num_envs, 6)`` world-frame ``[force (N), torque about reference (N m)]`` on ``actor`` (a ManiSkill Actor);
    contacts with the entities in ``ignore`` (CPU: the fingers holding it) are left out."""
    num_envs = reference.shape[0]
    if scene.gpu_sim_enabled:
        force = actor.get_net_contact_forces()
        return torch.cat([force, torch.zeros_like(force)], dim=1)
    entities = {obj: i for i, obj in enumerate(actor._objs)}
    ref = reference.detach().cpu().numpy()
    impulses: list[list] = [[] for _ in range(num_envs)]  # per env: signed impulses, then contact positions
    positions: list[list] = [[] for _ in range(num_envs)]
    for k, sub_scene in enumerate(scene.sub_scenes):
        for contact in sub_scene.get_contacts():
            e0, e1 = contact.bodies[0].entity, contact.bodies[1].entity
            if e0 in entities:
                i, sign = entities[e0], 1.0  # the impulse acts on the first body
            elif e1 in entities:
                i, sign = entities[e1], -1.0
            else:
                continue
            if (e1 if sign > 0 else e0) in ignore:
                continue
            i = i if len(entities) > 1 else k
            for point in contact.points:
                impulses[i].append(point.impulse if sign > 0 else -point.impulse)
                positions[i].append(point.position)
    wrench = np.zeros((num_envs, 6))
    for i in range(num_envs):
        if impulses[i]:
            # per point in the impulses' precision, then summed point after point in float64 from +0 (cumsum is
            # sequential, unlike sum's pairwise reduction): the same numbers as adding up a loop over the points
            f = np.stack(impulses[i]) / dt
            torque = np.cross(np.stack(positions[i]) - ref[i], f)
            wrench[i, :3] = 0.0 + np.cumsum(f, axis=0, dtype=np.float64)[-1]
            wrench[i, 3:] = 0.0 + np.cumsum(torque, axis=0, dtype=np.float64)[-1]
    return torch.as_tensor(wrench, dtype=reference.dtype, device=reference.device)


def touching(scene, entity, others) -> set:
    """Which of the entities ``others`` touch ``entity`` (CPU, one sub-scene: contact points with an impulse)."""
    others = set(others)
    found = set()
    for contact in scene.sub_scenes[0].get_contacts():
        e0, e1 = contact.bodies[0].entity, contact.bodies[1].entity
        other = e1 if e0 is entity else e0 if e1 is entity else None
        if other in others and any(np.linalg.norm(p.impulse) > 0 for p in contact.points):
            found.add(other)
    return found


def pair_forces(scene, dt: float, keep=None) -> list[tuple[object, object, float]]:
    """CPU, one sub-scene: ``(entity_a, entity_b, force)`` for every pair of entities in contact in the last physics
    step, the force (N) the norm of the pair's summed contact impulses over the step ``dt``. ``keep(entity_a,
    entity_b)``, if given, picks the pairs whose points are summed (the rest are skipped unread)."""
    totals: dict[tuple, np.ndarray] = {}
    for contact in scene.sub_scenes[0].get_contacts():
        pair = (contact.bodies[0].entity, contact.bodies[1].entity)
        if keep is not None and not keep(*pair):
            continue
        impulse = totals.setdefault(pair, np.zeros(3))
        for point in contact.points:
            impulse += point.impulse
    return [(e0, e1, float(np.linalg.norm(impulse)) / dt) for (e0, e1), impulse in totals.items()]
