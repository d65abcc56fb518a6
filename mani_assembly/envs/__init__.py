"""ManiSkill tasks of mani-assembly, registered with gymnasium and ManiSkill when this package is imported.

This follows ManiSkill's convention (``import mani_skill.envs`` registers its tasks)::

    import gymnasium as gym
    import mani_assembly.envs  # noqa: F401

    env = gym.make("FMBPegInsert-v1", peg="hexagon")

or, without the import, ``gym.make("mani_assembly.envs:FMBPegInsert-v1", ...)``. ``import mani_assembly`` alone
registers nothing: it stays free of torch, SAPIEN and ManiSkill, for the planner and the leaderboard.
"""

from mani_assembly.envs.assembly import AssemblyEnv
from mani_assembly.envs.assembly_step import AssemblyStepEnv
from mani_assembly.envs.fmb_peg_insert import FMBPegInsertEnv

__all__ = ["AssemblyEnv", "AssemblyStepEnv", "FMBPegInsertEnv"]
