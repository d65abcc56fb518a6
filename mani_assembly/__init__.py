"""mani-assembly: ManiSkill3 tasks and a benchmark for generalizable multi-part robotic assembly.

``import mani_assembly`` registers the tasks (``FMBPegInsert-v1``) with gymnasium and ManiSkill.
"""

__version__ = "0.1.0"

from mani_assembly import envs  # noqa: E402,F401  (registers the environments)
