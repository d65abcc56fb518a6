"""mani-assembly: ManiSkill3 tasks and a benchmark for generalizable multi-part robotic assembly.

``import mani_assembly`` is light (no torch, SAPIEN or ManiSkill): the offline planner, ``plan check`` and the
leaderboard use it. The tasks are registered by ``import mani_assembly.envs``, as ManiSkill's own are by
``import mani_skill.envs``.
"""

__version__ = "0.1.0"
