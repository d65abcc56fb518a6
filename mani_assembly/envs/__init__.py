"""ManiSkill tasks of mani-assembly, registered on import."""

from mani_assembly.envs.fmb_peg_insert import FMBPegInsertEnv

__all__ = ["FMBPegInsertEnv"]
