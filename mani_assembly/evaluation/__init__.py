"""Evaluation: statistics of success rates, the protocol and the results file that build on them.

The statistics are imported eagerly (numpy only); the protocol's ``RESULTS_SCHEMA_VERSION`` and
``verification_seed_start`` load ``mani_assembly.evaluation.results`` on first use.
"""

import importlib

from mani_assembly.evaluation.stats import paired_bootstrap_mean, seed_spread, wilson_interval

_LAZY = ("RESULTS_SCHEMA_VERSION", "verification_seed_start")

__all__ = ["paired_bootstrap_mean", "seed_spread", "wilson_interval", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module("mani_assembly.evaluation.results"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
