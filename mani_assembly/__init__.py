"""mani-assembly: ManiSkill3 tasks and a benchmark for generalizable multi-part robotic assembly."""

__version__ = "0.1.0"
