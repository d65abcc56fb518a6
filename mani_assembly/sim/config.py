"""Simulation settings for tight-clearance contact, measured in docs/physics.md.

ManiSkill's defaults (contact offset 20 mm) leave stale "ghost" rim contacts that jam misaligned pegs below 1 mm
clearance; a small contact offset with rest offset 0 and TGS removes them. Every task that inserts parts uses these.
"""

from __future__ import annotations

from mani_skill.utils.structs.types import DefaultMaterialsConfig, SceneConfig, SimConfig

from mani_assembly.sim.settings import (
    CONTACT_OFFSET,
    CONTROL_FREQ,
    FRICTION,
    SIM_FREQ,
    SOLVER_POSITION_ITERATIONS,
    SOLVER_VELOCITY_ITERATIONS,
)


def contact_sim_config(
    sim_freq: int = SIM_FREQ,
    control_freq: int = CONTROL_FREQ,
    contact_offset: float = CONTACT_OFFSET,
    solver_position_iterations: int = SOLVER_POSITION_ITERATIONS,
    solver_velocity_iterations: int = SOLVER_VELOCITY_ITERATIONS,
    friction: float = FRICTION,
    enable_pcm: bool = True,
    **sim_kwargs,
) -> SimConfig:
    """ManiSkill ``SimConfig`` for millimetre-clearance insertion (TGS, PCM on, small contact offset, rest 0)."""
    return SimConfig(
        sim_freq=sim_freq,
        control_freq=control_freq,
        scene_config=SceneConfig(
            contact_offset=contact_offset,
            rest_offset=0.0,
            solver_position_iterations=solver_position_iterations,
            solver_velocity_iterations=solver_velocity_iterations,
            enable_pcm=enable_pcm,
            enable_tgs=True,
        ),
        default_materials_config=DefaultMaterialsConfig(
            static_friction=friction, dynamic_friction=friction, restitution=0.0
        ),
        **sim_kwargs,
    )


CONTACT_SIM_CONFIG = contact_sim_config()
