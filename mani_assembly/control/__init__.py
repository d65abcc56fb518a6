"""Control laws and switching logic, as small pure modules the envs and controllers wire in."""

from mani_assembly.control.admittance import (
    REMOTE_CENTRE,
    AdmittanceConfig,
    AdmittanceState,
    admittance_step,
    apply_admittance_offset,
    check_admittance_stability,
    max_stable_dt,
    reset_admittance_state,
    wrench_about,
    zero_admittance_state,
)
from mani_assembly.control.stuck import StuckConfig, StuckDetector

__all__ = [
    "REMOTE_CENTRE",
    "AdmittanceConfig",
    "AdmittanceState",
    "StuckConfig",
    "StuckDetector",
    "admittance_step",
    "apply_admittance_offset",
    "check_admittance_stability",
    "max_stable_dt",
    "reset_admittance_state",
    "wrench_about",
    "zero_admittance_state",
]
