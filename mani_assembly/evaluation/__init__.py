"""Evaluation: statistics of success rates (the protocol and the results file build on these)."""

from mani_assembly.evaluation.stats import wilson_interval

__all__ = ["wilson_interval"]
