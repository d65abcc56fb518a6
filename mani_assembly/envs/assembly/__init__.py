"""``Assembly-v1``, a whole planned assembly in one two-arm rollout, in these modules:

- :mod:`.script`: the plan compiled into a flat list of operations (pure);
- :mod:`.operations`: each operation kind as an explicit state, run against the simulator;
- :mod:`.contact_rules` (pure) and :mod:`.transit`: which contacts a transit may have, and the watch that reads them;
- :mod:`.parts`: the parts, modelled once, built in every scene and laid in their fixtures at every reset;
- :mod:`.env`: the ManiSkill task, its scene, episodes, observations and report.
"""

from mani_assembly.envs.assembly.env import FAILURE_REASONS, AssemblyEnv

__all__ = ["FAILURE_REASONS", "AssemblyEnv"]
