"""Policy networks shared by training (``baselines/``) and evaluation."""

from mani_assembly.policies.mlp import MLPActorCritic, load_policy

__all__ = ["MLPActorCritic", "load_policy"]
