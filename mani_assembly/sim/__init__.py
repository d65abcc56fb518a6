"""Simulator-side building blocks shared by every task.

- :mod:`mani_assembly.sim.settings`: the contact settings as plain numbers (no simulator import);
- :mod:`mani_assembly.sim.config`: ManiSkill's ``SimConfig`` built from them;
- :mod:`mani_assembly.sim.actors`: actors of exact convex pieces, cooked at 100x;
- :mod:`mani_assembly.sim.contacts`: contact read-out.

Nothing is imported here, so that ``import mani_assembly.sim.settings`` stays free of SAPIEN and ManiSkill.
"""
