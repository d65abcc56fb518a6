"""Robots that ManiSkill 3.0.1 does not register itself (an arm-only xArm7 from the URDF it ships)."""

from mani_assembly.agents.xarm7 import XArm7

__all__ = ["XArm7"]
