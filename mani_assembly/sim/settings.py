"""The contact settings as plain numbers, chosen from the clearance ladder (docs/physics.md).

Kept apart from :mod:`mani_assembly.sim.config` (which builds ManiSkill's ``SimConfig``) so that the offline planner
can read them without importing ManiSkill or torch.
"""

SIM_FREQ = 250
CONTROL_FREQ = 25
CONTACT_OFFSET = 0.002
SOLVER_POSITION_ITERATIONS = 10
SOLVER_VELOCITY_ITERATIONS = 1
FRICTION = 0.3
