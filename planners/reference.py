"""A fixed reference workload for planning cost: what the planner spends its time on (Panda FK + FCL link posing
and collision queries against exact meshes, damped-least-squares IK), in a fixed, seeded amount.

Planning cost is reported as CPU seconds and as a ratio to this workload's CPU seconds measured in the same process
(``summary.reference_ratio`` in a plan, ``mani-assembly bench --planner``): the ratio moves much less than seconds
between machines and under load, because both share the same cache, clock and contention.
"""

from __future__ import annotations

import time

import numpy as np

REFERENCE_CONFIGS = 1000
REFERENCE_IK = 20


def reference_workload(seed: int = 0) -> int:
    """Run the workload once; returns the number of collisions found (a checksum: it must not change)."""
    import trimesh

    from mani_assembly.geometry.collide import collides, group_manager, mesh_body
    from planners.robot import NEUTRAL_Q, PandaArm

    rng = np.random.default_rng(seed)
    arm = PandaArm("reference", np.eye(4))
    box = trimesh.creation.box(extents=[0.3, 0.3, 0.2])
    box.apply_translation([0.5, 0.0, 0.1])
    obstacle = group_manager([mesh_body(box.vertices, box.faces)])
    hits = 0
    for _ in range(REFERENCE_CONFIGS):
        arm.set_config(rng.uniform(arm.lower, arm.upper), 0.02)
        hits += collides(arm.manager, obstacle)
    for _ in range(REFERENCE_IK):
        target = arm.fk(NEUTRAL_Q + rng.normal(scale=0.2, size=7))
        hits += arm.ik(target, [NEUTRAL_Q]) is not None
    return hits


def reference_cpu_seconds(rounds: int = 3) -> float:
    """Median CPU seconds of :func:`reference_workload` over ``rounds`` runs (the first run's imports are excluded
    by a warm-up)."""
    reference_workload()
    times = []
    for _ in range(rounds):
        c = time.process_time()
        reference_workload()
        times.append(time.process_time() - c)
    return float(np.median(times))
