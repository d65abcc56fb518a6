"""Rigid grasps and welds: a D6 drive that locks one body to another at a given relative pose.

The translation is held by zero-width limits and the rotation by a stiff slerp drive (1e4 N m/rad: 0.05 mrad under a
0.5 N m contact torque in the peg task). Keep other contacts between the two bodies out of the loop (the fingers of a
hand that holds a part by such a lock): PhysX resolves the closed loop by letting the part turn in the hand, 0.4 deg
measured in Assembly-v1 with a finger pressing 130 N.
"""

from __future__ import annotations

import sapien
from mani_skill.utils.structs.pose import Pose

RIGID_ROT_STIFFNESS = 1e4  # N m / rad
RIGID_ROT_DAMPING = 10.0  # N m s / rad


def rigid_attach(
    scene,
    parent,
    child,
    pose_in_parent: sapien.Pose | Pose | None = None,
    rotation_stiffness: float = RIGID_ROT_STIFFNESS,
):
    """Lock ``child`` (a ManiSkill Actor) to ``parent`` (Actor or Link) with the child's frame at ``pose_in_parent``
    (the child in the parent's frame; identity by default), its rotation held by a slerp drive of
    ``rotation_stiffness`` (N m / rad). Returns ManiSkill's ``Drive``; :func:`detach` undoes it."""
    drive = scene.create_drive(
        parent, pose_in_parent if pose_in_parent is not None else sapien.Pose(), child, sapien.Pose()
    )
    for joint in drive._objs:
        joint.set_limit_x(0, 0)
        joint.set_limit_y(0, 0)
        joint.set_limit_z(0, 0)
        joint.set_drive_property_slerp(rotation_stiffness, RIGID_ROT_DAMPING, 1e10, "force")
        joint.set_drive_target(sapien.Pose())
    return drive


def detach(drive) -> None:
    """Remove a drive made by :func:`rigid_attach` from the simulation (CPU)."""
    for joint in drive._objs:
        joint.entity.remove_component(joint)


def set_gravity(actor, on: bool) -> None:
    """Switch gravity on or off for every body of a dynamic ManiSkill Actor (a part carried weightless, or not)."""
    for obj in actor._objs:
        obj.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent).disable_gravity = not on
