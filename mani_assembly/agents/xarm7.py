"""An xArm7 arm (no hand) from the URDF that ships with mani-skill, for zero-shot embodiment transfer.

ManiSkill 3.0.1 registers only ``xarm7_ability`` (with a dexterous hand); our tasks hold the part rigidly at the
flange, so the plain arm is what we need. Controllers mirror the Panda's: ``pd_joint_pos`` and ``pd_ee_pose``.
"""

from __future__ import annotations

import numpy as np
import sapien
from mani_skill import PACKAGE_ASSET_DIR
from mani_skill.agents.base_agent import BaseAgent, Keyframe
from mani_skill.agents.controllers import PDEEPoseControllerConfig, PDJointPosControllerConfig
from mani_skill.agents.registration import REGISTERED_AGENTS, register_agent
from mani_skill.utils import sapien_utils

UID = "xarm7"


class XArm7(BaseAgent):
    uid = UID
    urdf_path = f"{PACKAGE_ASSET_DIR}/robots/xarm7/xarm7.urdf"
    keyframes = dict(
        rest=Keyframe(qpos=np.array([0.0, -0.4, 0.0, 0.5, 0.0, 0.9, 0.0]), pose=sapien.Pose()),
    )
    arm_joint_names = [f"joint{i}" for i in range(1, 8)]
    ee_link_name = "link_eef"
    arm_stiffness = 1e3
    arm_damping = 1e2
    arm_force_limit = 100

    @property
    def _controller_configs(self):
        pd_joint_pos = PDJointPosControllerConfig(
            self.arm_joint_names,
            lower=None,
            upper=None,
            stiffness=self.arm_stiffness,
            damping=self.arm_damping,
            force_limit=self.arm_force_limit,
            normalize_action=False,
        )
        pd_ee_pose = PDEEPoseControllerConfig(
            joint_names=self.arm_joint_names,
            pos_lower=-2.0,
            pos_upper=2.0,
            stiffness=self.arm_stiffness,
            damping=self.arm_damping,
            force_limit=self.arm_force_limit,
            ee_link=self.ee_link_name,
            urdf_path=self.urdf_path,
            use_delta=False,
            normalize_action=False,
        )
        return dict(pd_joint_pos=dict(arm=pd_joint_pos), pd_ee_pose=dict(arm=pd_ee_pose))

    def _after_init(self):
        self.tcp = sapien_utils.get_obj_by_name(self.robot.get_links(), self.ee_link_name)


if UID not in REGISTERED_AGENTS:
    register_agent()(XArm7)
