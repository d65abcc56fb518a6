"""Arm drivers: put a robot's tool frame where the insertion core asks, and screen task instances for reach.

One driver per env, built in ``_load_agent``, for the three supported robots:

- ``floating_panda_gripper``: a free Panda hand; tool targets become exact joint targets of its 6-DoF chain, whose
  base is aligned with the start pose at each reset so its Euler joints stay far from gimbal lock;
- ``panda`` and ``xarm7`` on the CPU: joint targets from our pinocchio IK (:class:`~mani_assembly.control.ik.ArmIK`,
  40x faster than ``pd_ee_pose``'s CPU IK, and inside the joint limits);
- arms on the GPU: ManiSkill's batched differential IK of ``pd_ee_pose`` (untested: see README, GPU: not yet).

The reach screen (:meth:`ArmDriver.plan_path`) chains IK along a tool path as the controller will, within 1 mm / 1 deg,
``JOINT_LIMIT_MARGIN`` inside the joint limits, with the arm's skeleton clear of the ground and of obstacle boxes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import torch
from mani_skill.utils.geometry.rotation_conversions import (
    matrix_to_euler_angles,
    quaternion_apply,
    quaternion_invert,
    quaternion_to_matrix,
)
from mani_skill.utils.structs.pose import Pose

from mani_assembly.control.ik import ArmIK
from mani_assembly.frames import compose_poses, invert_pose, pose_matrix
from mani_assembly.plans.poses import pose_to_matrix
from mani_assembly.rotations import quaternion_to_euler_xyz

FLOATING = "floating_panda_gripper"
ARM_GROUND_CLEARANCE = 0.05  # m, the arm's skeleton (segments between link origins) above the ground
ARM_OBSTACLE_CLEARANCE = 0.07  # m, the arm's skeleton from an obstacle box (Panda links are ~6 cm in radius)
ARM_GROUND_MARGIN = 0.005  # m, every vertex of the arm's collision shapes above the ground
JOINT_LIMIT_MARGIN = 0.05  # rad
IK_LIMIT_RETRIES = 4  # re-solves of an IK solution clamped back inside the joint limits
GRIPPER_LOW, GRIPPER_HIGH = -0.01, 0.04  # the Panda gripper controller's range (normalized to [-1, 1])


@dataclass(frozen=True)
class ObstacleBox:
    """A box the arm's skeleton must keep ``ARM_OBSTACLE_CLEARANCE`` from: ``pose (1, 7)`` world, centre and half
    extents (m) in that frame; ``name`` is the rejection reason."""

    name: str
    pose: torch.Tensor
    centre: torch.Tensor
    half_extent: torch.Tensor


@lru_cache(maxsize=4)
def _arm_ik(urdf_path: str, ee_link: str, joints: tuple[str, ...]) -> ArmIK:
    return ArmIK(urdf_path, ee_link, list(joints))


def gripper_action(finger_half_width: torch.Tensor) -> torch.Tensor:
    """The Panda gripper controller's normalized action that puts each finger at ``finger_half_width`` (m)."""
    width = finger_half_width.clamp(min=GRIPPER_LOW, max=GRIPPER_HIGH)
    return 2.0 * (width - GRIPPER_LOW) / (GRIPPER_HIGH - GRIPPER_LOW) - 1.0


def control_mode_for(robot_uids: str, gpu: bool) -> str:
    """The controller our object actions drive: joint targets, except arms on the GPU (``pd_ee_pose``)."""
    return "pd_ee_pose" if gpu and robot_uids != FLOATING else "pd_joint_pos"


class ArmDriver:
    """Tool-frame targets to agent actions, placement at reset, and the reach screen, for one robot."""

    def __init__(self, agent: Any, robot_uids: str, device: torch.device, gpu: bool):
        self.agent, self.robot_uids, self.device, self.gpu = agent, robot_uids, device, gpu
        self.floating = robot_uids == FLOATING
        self.ik: ArmIK | None = None
        self._link_points: list[tuple[Any, np.ndarray]] | None = None
        self.floating_base: Pose | None = None
        self._floating_base_inv: torch.Tensor | None = None
        self._tcp_offset: Pose | None = None
        if not self.floating and agent.control_mode == "pd_joint_pos":
            joints = tuple(agent.arm_joint_names)
            active = [j.name for j in agent.robot.get_active_joints()]
            if list(active[: len(joints)]) != list(joints):
                raise RuntimeError(f"{robot_uids}: arm joints {joints} are not the first active joints {active}")
            self.ik = _arm_ik(str(agent.urdf_path), agent.ee_link_name, joints)

    @property
    def screens_reach(self) -> bool:
        """Whether instances are screened for reach (CPU arms, one env)."""
        return not self.floating and not self.gpu

    # ------------------------------------------------------------------ inverse kinematics
    def arm_ik_solve(self, tcp_world: Pose, qpos: torch.Tensor) -> torch.Tensor | None:
        """Arm joint positions ``(b, arm dof)`` putting the tool at ``tcp_world``, searched from ``qpos``.

        CPU: :class:`~mani_assembly.control.ik.ArmIK` (best effort, inside the joint limits). GPU: the arm
        controller's own IK (``pd_ee_pose``), which returns None where it fails.
        """
        if self.ik is None:
            return self.agent.controller.controllers["arm"].kinematics.compute_ik(tcp_world, qpos)
        # in float64 with our pose functions: ManiSkill's Pose product and inverse cost 0.5 ms a step here
        base_inv = invert_pose(self.agent.robot.pose.raw_pose.double())
        local = compose_poses(base_inv, tcp_world.raw_pose.double()).cpu().numpy()
        n = len(self.agent.arm_joint_names)
        q0 = qpos[:, :n].double().cpu().numpy()
        out = [self.ik.solve(pose_to_matrix(p), q).q for p, q in zip(local, np.broadcast_to(q0, (len(local), n)))]
        return torch.as_tensor(np.stack(out), dtype=torch.float32, device=self.device)

    def ik_seeds(self, tcp: Pose) -> list[torch.Tensor]:
        """Deterministic IK seeds: the rest pose turned towards the target, the wrist turned by 0, +-90, 180 deg."""
        rest = torch.as_tensor(self.agent.keyframes["rest"].qpos, dtype=torch.float32, device=self.device)[None]
        limits = self.agent.robot.get_qlimits()[0]
        wrist = len(self.agent.arm_joint_names) - 1
        seeds = []
        for turn in (0.0, np.pi / 2, -np.pi / 2, np.pi, -np.pi):
            q = rest.clone()
            q[0, 0] = torch.atan2(tcp.p[0, 1], tcp.p[0, 0])
            q[0, wrist] += turn
            if limits[wrist, 0] <= q[0, wrist] <= limits[wrist, 1]:
                seeds.append(q)
        return seeds

    def ik_candidates(self, tcp: Pose):
        """Distinct joint-limit-respecting IK solutions for ``tcp``, one per seed that yields one (a generator)."""
        for seed in self.ik_seeds(tcp):
            q = self.solve_ik(tcp, [seed])
            if q is not None:
                yield q

    def solve_ik(self, tcp: Pose, seeds: list[torch.Tensor]) -> torch.Tensor | None:
        """Joint positions putting the tool at ``tcp`` within 1 mm / 1 deg and ``JOINT_LIMIT_MARGIN`` inside the limits.

        A solution outside the limits is clamped to the margin and re-solved from there (a few times), which walks
        it back along the arm's null space when the target allows. Leaves the robot at the returned joint positions.
        """
        limits = self.agent.robot.get_qlimits()[0]
        for q0 in seeds:
            qpos = q0.clone()
            for _ in range(IK_LIMIT_RETRIES):
                q = self.arm_ik_solve(tcp, qpos.clone())
                if q is None:
                    break
                n = q.shape[1]
                low, high = limits[:n, 0] + JOINT_LIMIT_MARGIN, limits[:n, 1] - JOINT_LIMIT_MARGIN
                inside = bool(((q[0] >= low) & (q[0] <= high)).all())
                qpos[:, :n] = torch.minimum(torch.maximum(q, low), high)
                if not inside:
                    continue
                self.agent.robot.set_qpos(qpos)
                err = self.agent.tcp.pose.inv() * tcp
                angle = 2 * torch.acos(err.q[:, 0].abs().clamp(max=1.0))
                if torch.linalg.norm(err.p) <= 1e-3 and angle <= np.deg2rad(1.0):
                    return qpos
                break
        return None

    # ------------------------------------------------------------------ the reach screen
    def lowest_link_point(self) -> float:
        """The lowest point (world z, m) of the moving links' collision shapes in the current configuration (env 0)."""
        if self._link_points is None:  # every moving link's convex-mesh and box vertices in the link frame, once
            self._link_points = []
            root = self.agent.robot.root.name
            for link in self.agent.robot.get_links():
                if link.name == root:  # the base stands on the ground
                    continue
                points = []
                for shape in link._objs[0].collision_shapes:
                    if hasattr(shape, "get_vertices"):
                        v = shape.get_vertices() * shape.get_scale()
                    elif hasattr(shape, "half_size"):
                        v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * shape.half_size
                    else:
                        continue
                    local = shape.get_local_pose().to_transformation_matrix()
                    points.append(v @ local[:3, :3].T + local[:3, 3])
                if points:
                    self._link_points.append((link, np.concatenate(points)))
        lowest = np.inf
        for link, points in self._link_points:
            m = pose_matrix(link.pose)
            lowest = min(lowest, float((points @ m[2, :3] + m[2, 3]).min()))
        return lowest

    def arm_clear_of(self, obstacles: Sequence[ObstacleBox]) -> tuple[bool, str]:
        """A cheap collision screen of the robot's current configuration against the ground and obstacle boxes.

        Every vertex of the arm's collision shapes must stay ``ARM_GROUND_MARGIN`` above the ground (a Panda's
        link 6 reaches 4 cm below its link origins: an instance that starts it in the ground kicks the arm away), and
        points along the arm's skeleton (segments between consecutive link origins from the first moving link up to
        the wrist; the hand and fingers sit next to the work by design) ``ARM_GROUND_CLEARANCE`` above the ground and
        ``ARM_OBSTACLE_CLEARANCE`` away from every box.
        """
        links = self.agent.robot.get_links()
        names = [link.name for link in links]
        root = self.agent.robot.root.name
        keep = [
            links[i].pose.p[0]
            for i, n in enumerate(names)
            if n != root and not any(k in n for k in ("finger", "tcp", "hand", "eef", "link7", "link8"))
        ]
        pts = torch.stack(keep)
        s = torch.linspace(0.0, 1.0, 5, device=pts.device)[:, None, None]
        pts = (pts[:-1][None] * (1 - s) + pts[1:][None] * s).reshape(-1, 3)
        if (pts[:, 2] < ARM_GROUND_CLEARANCE).any() or self.lowest_link_point() < ARM_GROUND_MARGIN:
            return False, "ground"
        for box in obstacles:
            local = quaternion_apply(quaternion_invert(box.pose[:, 3:]).expand(len(pts), 4), pts - box.pose[:, :3])
            outside = ((local - box.centre.to(pts.device)).abs() - box.half_extent.to(pts.device)).clamp(min=0.0)
            if (torch.linalg.norm(outside, dim=1) < ARM_OBSTACLE_CLEARANCE).any():
                return False, box.name
        return True, ""

    def plan_path(self, tcps: Sequence[Pose], obstacles: Sequence[ObstacleBox]) -> tuple[torch.Tensor | None, str]:
        """Check that the arm can track tool poses ``tcps`` (start first), as its controller will.

        The start is solved from a few seeds; then IK is chained along the path from the previous solution. Every
        waypoint must be reached within 1 mm / 1 deg, inside the limits, clear of ground and obstacles.
        Returns (start joint positions or None, the reason for a rejection).
        """
        why = "ik"
        for q_start in self.ik_candidates(tcps[0]):
            ok, why = self.arm_clear_of(obstacles)
            q = q_start
            for tcp in tcps[1:]:
                if not ok:
                    break
                q = self.solve_ik(tcp, [q])
                if q is None:
                    ok, why = False, "ik along path"
                else:
                    ok, why = self.arm_clear_of(obstacles)
            if ok:
                return q_start, ""
        return None, why

    def redraw_until_reachable(self, draw, plan, max_draws: int, batched: bool, failure: str):
        """Draw placements (``draw() -> placement``) until the arm can follow the path (``plan(placement) ->
        (start qpos | None, why)``); returns ``(placement, start qpos)``. The free gripper and batched envs take the
        first draw (qpos None). Raises ``RuntimeError`` with ``failure`` and the rejection counts after
        ``max_draws``: an unreachable placement would throw the arm against its joint limits or into the work, which
        is a broken task instance, not a hard one."""
        if not self.screens_reach or batched:
            return draw(), None
        reasons: dict[str, int] = {}
        for _ in range(max_draws):
            placement = draw()
            qpos, why = plan(placement)
            if qpos is not None:
                return placement, qpos
            reasons[why] = reasons.get(why, 0) + 1
        raise RuntimeError(f"{failure} for {self.robot_uids} in {max_draws} draws (rejections {reasons})")

    # ------------------------------------------------------------------ placement and actions
    def floating_tcp_offset(self) -> Pose:
        """The tool frame in the free gripper's base frame at zero joint positions."""
        if self._tcp_offset is None:
            robot = self.agent.robot
            n = robot.pose.raw_pose.shape[0]
            robot.set_pose(Pose.create_from_pq(torch.zeros((n, 3), device=self.device)))
            robot.set_qpos(torch.zeros((n, robot.max_dof), device=self.device))
            self._tcp_offset = Pose.create(self.agent.tcp.pose.raw_pose.clone())
        return self._tcp_offset

    def place(
        self,
        env_idx: torch.Tensor,
        tcp_target: Pose,
        finger_half_width: torch.Tensor,
        start_qpos: torch.Tensor | None = None,
        replan=None,
    ) -> None:
        """Put the robot's tool frame at ``tcp_target`` (world): by IK for arms, exactly for the free gripper.

        ``start_qpos``: the joint positions the reach screen found for the path's start (a guided start further
        along the path chains IK from it). ``replan() -> (qpos | None, why)`` is called for one env without them.
        """
        b = len(env_idx)
        robot = self.agent.robot
        if self.floating:
            base = tcp_target * self.floating_tcp_offset().inv()
            robot.set_pose(base)
            self.floating_base = Pose.create(base.raw_pose.clone())
            self._floating_base_inv = None
            qpos = torch.zeros((b, robot.max_dof), device=self.device)
        else:
            qpos = start_qpos if b == 1 else None
            if qpos is not None:
                qpos = self.solve_ik(tcp_target, [qpos])
            if qpos is None and b == 1 and replan is not None:
                qpos = replan()
            if qpos is None:  # unreachable (explicit placement) or batched: best effort, inside the joint limits
                rest = torch.as_tensor(self.agent.keyframes["rest"].qpos, dtype=torch.float32, device=self.device)
                qpos = rest.expand(b, -1).clone()
                arm_q = self.arm_ik_solve(tcp_target, qpos.clone())
                if arm_q is not None:
                    limits = robot.get_qlimits()[0, : arm_q.shape[1]]
                    qpos[:, : arm_q.shape[1]] = torch.minimum(torch.maximum(arm_q, limits[:, 0]), limits[:, 1])
            qpos = qpos.clone()
        if "gripper" in self.agent.controller.controllers:
            qpos[:, -2:] = finger_half_width[:, None].clamp(max=GRIPPER_HIGH)
        robot.set_qpos(qpos)
        robot.set_qvel(torch.zeros_like(qpos))

    def tool_target_to_action(self, tcp_world: Pose, finger_half_width: torch.Tensor) -> torch.Tensor:
        """The agent action that moves the tool frame to ``tcp_world`` with the fingers at ``finger_half_width``."""
        if self.floating:
            # exact inverse of the free gripper's chain: translation x, y, z then rotations about x, y, z
            if self._floating_base_inv is None:
                self._floating_base_inv = invert_pose(self.floating_base.raw_pose)
                self._tcp_offset_inv = invert_pose(self.floating_tcp_offset().raw_pose)
            local = compose_poses(self._floating_base_inv, compose_poses(tcp_world.raw_pose, self._tcp_offset_inv))
            arm = torch.cat([local[:, :3], quaternion_to_euler_xyz(local[:, 3:])], dim=1)
        elif self.ik is not None:
            arm = self.arm_ik_solve(tcp_world, self.agent.robot.get_qpos())
        else:
            local = self.agent.robot.pose.inv() * tcp_world
            arm = torch.cat([local.p, matrix_to_euler_angles(quaternion_to_matrix(local.q), "XYZ")], dim=1)
        if "gripper" not in self.agent.controller.controllers:
            return arm
        return torch.cat([arm, gripper_action(finger_half_width[:, None])], dim=1)
