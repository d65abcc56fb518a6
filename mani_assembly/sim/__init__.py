"""Simulator-side building blocks shared by every task: convex-piece actors and the contact settings."""

from mani_assembly.sim.actors import PiecesActorBuilder, build_pieces_actor
from mani_assembly.sim.config import CONTACT_SIM_CONFIG, contact_sim_config

__all__ = ["CONTACT_SIM_CONFIG", "PiecesActorBuilder", "build_pieces_actor", "contact_sim_config"]
