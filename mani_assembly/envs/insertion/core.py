"""The insertion core: the state and laws of one held-part insertion per env, shared by every insertion task.

A task (the FMB peg, one step of an assembly, each step of a whole assembly) hands the core its instance: the goal
pose of the held part's reference frame, the insertion axis, the insertion length, the pre-insertion distance, the
nominal grasp and the in-hand error. The core owns everything that follows from it, batched over envs:

- the straight planned path from ``pre`` before the joint's entry to the goal (``path_poses``);
- the grasp the controller knows (``nominal_grasp``) and the one that holds (``true_grasp``);
- object delta-pose actions in the world frame, through the admittance law, into a tool-frame target;
- the held part's velocity from pose differences (PhysX's reported velocity is off under joints at rest);
- success (depth along the axis, lateral offset from it, orientation error) and the shaping potential.

It holds no simulator objects: poses come in as tensors, and the env applies what comes out.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from mani_skill.utils.structs.pose import Pose

from mani_assembly.control.admittance import (
    AdmittanceConfig,
    admittance_step,
    apply_admittance_offset,
    check_admittance_stability,
    reset_admittance_state,
    wrench_about,
    zero_admittance_state,
)
from mani_assembly.frames import compose_poses, invert_pose
from mani_assembly.protocol import DEFAULT_NOISE_MODE, check_noise_mode
from mani_assembly.rotations import (
    axis_angle_to_quaternion,
    quaternion_apply,
    quaternion_invert,
    quaternion_multiply,
    quaternion_to_axis_angle,
)

PATH_WAYPOINTS = 16


@dataclass(frozen=True)
class ActionConfig:
    """How a ``[-1, 1]^6`` object action becomes a motion: scales, admittance, and the command's lead."""

    pos_scale: float = 0.01
    """Metres per unit of the translation half of an action."""
    rot_scale: float = 0.1
    """Radians per unit of the rotation half (an axis-angle vector)."""
    admittance: AdmittanceConfig | None = None
    """The compliance layer (None: deltas relative to the believed pose, no compliance)."""
    command_lead: float = 0.01
    """Under admittance, the commanded pose stays within this (m) and ten times this (rad) of the believed pose."""


def quaternion_angle(q: torch.Tensor) -> torch.Tensor:
    """Rotation angle (rad) of unit quaternions ``(B, 4)``."""
    return 2.0 * torch.acos(q[:, 0].abs().clamp(max=1.0))


class InsertionCore:
    """One insertion per env (see the module docstring). All tensors are ``(num_envs, ...)`` on ``device``."""

    def __init__(
        self,
        num_envs: int,
        device: torch.device,
        actions: ActionConfig,
        control_freq: int,
        sim_freq: int,
        noise_mode: str = DEFAULT_NOISE_MODE,
    ):
        self.noise_mode = check_noise_mode(noise_mode)
        if actions.admittance is not None:
            check_admittance_stability(actions.admittance, 1.0 / control_freq)
        self.num_envs, self.device, self.actions = num_envs, device, actions
        self.control_freq, self.sim_freq = int(control_freq), int(sim_freq)
        n, dev = num_envs, device
        self.goal_pose = torch.zeros((n, 7), device=dev)  # the held part's reference frame when inserted
        self.insertion_axis = torch.zeros((n, 3), device=dev)  # unit, the direction the part moves
        self.entry = torch.zeros((n, 3), device=dev)  # where the reference point enters the joint (depth 0)
        self.path_poses = torch.zeros((n, PATH_WAYPOINTS, 7), device=dev)
        self.nominal_grasp = torch.zeros((n, 7), device=dev)  # held part in the tool frame, as the controller knows it
        self.true_grasp = torch.zeros((n, 7), device=dev)  # held part in the tool frame, as it really is
        self.start_height = torch.zeros(n, device=dev)  # reference point's distance before the entry at reset (m)
        self.success_depth = torch.full((n,), 0.01, device=dev)
        self.success_lateral = torch.full((n,), 0.005, device=dev)
        self.success_angle = torch.full((n,), float("inf"), device=dev)
        self.prev_pose = torch.zeros((n, 7), device=dev)
        self.potential = torch.full((n,), float("nan"), device=dev)  # shaping potential after the last step
        self.admittance_state = zero_admittance_state(n, device=dev) if actions.admittance is not None else None
        self.command = torch.zeros((n, 7), device=dev)  # the commanded (virtual) object pose under admittance
        self.contact_wrench = torch.zeros((n, 6), device=dev)  # about the compliance centre
        self._grasp_inverse: tuple[torch.Tensor, int, torch.Tensor] | None = None  # see nominal_grasp_inverse

    # ------------------------------------------------------------------ the task instance
    def set_instance(
        self,
        env_idx: torch.Tensor,
        goal_pose: torch.Tensor,
        insertion_axis: torch.Tensor,
        insertion_length: torch.Tensor,
        pre: torch.Tensor,
        start_height: torch.Tensor,
        tcp_in_part: torch.Tensor,
        noise_translation: torch.Tensor,
        noise_rotation: torch.Tensor,
    ) -> Pose:
        """Set the instance of ``env_idx`` and return where the *tool* must start (through the planned grasp;
        inside the joint, through the true one).

        ``goal_pose (b, 7)``, ``insertion_axis (b, 3)`` unit, ``insertion_length``, ``pre`` and ``start_height``
        ``(b,)`` metres: the path runs from ``pre`` before the entry to the goal, ``insertion_length`` past it; the part
        starts on the path ``start_height`` before the entry (negative: inside the joint, where the true part is put on
        the path whatever the noise mode). ``tcp_in_part (b, 7)`` is the planned grasp (tool frame in the part frame);
        the error ``(noise_translation (b, 3) m, noise_rotation (b, 3) axis-angle rad)`` is applied
        in the tool frame: ``in_hand`` and ``hidden``, the true grasp is the planned one with the error and the
        controller knows the planned one (``nominal_grasp``); ``observation``, the true grasp is the planned one and
        the controller's ``nominal_grasp`` (hence every observed part pose) carries the error.
        """
        b = len(env_idx)
        axis = insertion_axis / torch.linalg.norm(insertion_axis, dim=1, keepdim=True)
        goal_p = goal_pose[:, :3]
        entry = goal_p - axis * insertion_length[:, None]
        self.goal_pose[env_idx] = goal_pose
        self.insertion_axis[env_idx] = axis
        self.entry[env_idx] = entry
        start_p = entry - axis * pre[:, None]
        s = torch.linspace(0.0, 1.0, PATH_WAYPOINTS, device=self.device)[None, :, None]
        path_p = start_p[:, None] * (1 - s) + goal_p[:, None] * s
        self.path_poses[env_idx] = torch.cat([path_p, goal_pose[:, None, 3:].expand(b, PATH_WAYPOINTS, 4)], dim=2)
        tcp_in_part_pose = Pose.create_from_pq(tcp_in_part[:, :3], tcp_in_part[:, 3:])
        part_in_tcp = tcp_in_part_pose.inv()
        error = Pose.create_from_pq(noise_translation, axis_angle_to_quaternion(noise_rotation))
        noisy = (error * part_in_tcp).raw_pose
        exact = self.noise_mode != "observation"  # the planned grasp is the controller's: the error is physical
        self.nominal_grasp[env_idx] = part_in_tcp.raw_pose if exact else noisy
        self.true_grasp[env_idx] = noisy if exact else part_in_tcp.raw_pose
        self.start_height[env_idx] = start_height
        self.potential[env_idx] = float("nan")  # the first step of an episode gets no shaping term
        start = Pose.create_from_pq(entry - axis * start_height[:, None], goal_pose[:, 3:])
        # a start inside the joint (a guided one) puts the *true* part on the path: no error fits in the clearance
        through = torch.where((start_height < 0)[:, None], invert_pose(self.true_grasp[env_idx]), tcp_in_part)
        return Pose(raw_pose=compose_poses(start.raw_pose, through))

    def move_instance(self, delta: Pose) -> None:
        """Move every env's joint rigidly by the world-frame motion ``delta`` (the joint is on a body that moves: the
        sub-assembly in a holding arm's hand). Goal, entry, axis and path move; grasps and admittance state do not."""
        goal = delta * Pose.create(self.goal_pose)
        self.goal_pose = goal.raw_pose
        self.entry = delta.p + quaternion_apply(delta.q, self.entry)
        self.insertion_axis = quaternion_apply(delta.q, self.insertion_axis)
        k = self.path_poses.shape[1]
        path = Pose.create(self.path_poses.reshape(-1, 7))
        moved = Pose.create(delta.raw_pose.repeat_interleave(k, dim=0)) * path
        self.path_poses = moved.raw_pose.reshape(-1, k, 7)

    def observed_pose(self, part_pose, tool) -> torch.Tensor:
        """The held part's pose ``(B, 7)`` as a policy observes it: the true pose (``in_hand``), or the tool pose
        through the controller's grasp (``hidden``: the believed pose, blind to the physical error; ``observation``:
        the grasp carries the episode's error). ``part_pose`` and ``tool`` are callables returning the part's raw pose
        and the tool's ``Pose``: only the one needed is read."""
        if self.noise_mode == "in_hand":
            return part_pose()
        return self.believed_object_pose(tool()).raw_pose

    def reset_motion(self, env_idx: torch.Tensor, tcp_pose: Pose, part_pose: Pose) -> None:
        """After the robot and the part are placed: velocity reference, admittance state, commanded pose."""
        believed = (tcp_pose * Pose.create(self.nominal_grasp[env_idx])).raw_pose
        self.prev_pose[env_idx] = part_pose.raw_pose if self.noise_mode == "in_hand" else believed
        self.contact_wrench = self.contact_wrench.clone()  # the last episode's wrench is not this one's
        self.contact_wrench[env_idx] = 0.0
        if self.admittance_state is not None:
            self.admittance_state = reset_admittance_state(self.admittance_state, env_idx)
            self.command[env_idx] = believed

    # ------------------------------------------------------------------ actions
    def believed_object_pose(self, tcp_pose: Pose) -> Pose:
        """The tool pose composed with the *nominal* grasp: where the controller thinks the part is."""
        return Pose(raw_pose=compose_poses(tcp_pose.raw_pose, self.nominal_grasp))

    def command_reference(self, tcp_pose: Pose) -> Pose:
        """The pose actions are deltas of: the commanded pose under admittance, else the believed pose."""
        if self.admittance_state is not None:
            return Pose(raw_pose=self.command)
        return self.believed_object_pose(tcp_pose)

    def object_target(self, action: torch.Tensor, tcp_pose: Pose) -> Pose:
        """The object pose an action asks for: :meth:`command_reference` moved by the scaled world-frame delta.

        Under admittance the commanded pose is kept within ``command_lead`` (m) and ``10 * command_lead`` (rad) of
        the believed pose, so a blocked part is not wound up against its obstacle.
        """
        cfg = self.actions
        base = self.command_reference(tcp_pose).raw_pose
        dp = action[:, :3] * cfg.pos_scale
        dq = axis_angle_to_quaternion(action[:, 3:] * cfg.rot_scale)
        target = torch.cat([base[:, :3] + dp, quaternion_multiply(dq, base[:, 3:])], dim=1)
        if self.admittance_state is not None:
            believed = self.believed_object_pose(tcp_pose).raw_pose
            offset = target[:, :3] - believed[:, :3]
            norm = torch.linalg.vector_norm(offset, dim=1, keepdim=True).clamp(min=1e-12)
            rot = quaternion_to_axis_angle(quaternion_multiply(target[:, 3:], quaternion_invert(believed[:, 3:])))
            angle = torch.linalg.vector_norm(rot, dim=1, keepdim=True).clamp(min=1e-12)
            rot = rot * (10.0 * cfg.command_lead / angle).clamp(max=1.0)
            target = torch.cat(
                [
                    believed[:, :3] + offset * (cfg.command_lead / norm).clamp(max=1.0),
                    quaternion_multiply(axis_angle_to_quaternion(rot), believed[:, 3:]),
                ],
                dim=1,
            )
            self.command = target
        return Pose(raw_pose=target)

    def compliance_centre(self, part_pose: torch.Tensor) -> torch.Tensor | None:
        """Where the admittance turns the part ``(B, 3)``, for the part at ``part_pose (B, 7)``: under a remote
        centre of compliance its reference point, which every task puts at the part's leading feature (the peg's
        tip; an assembly step's joint frame, ``plans.steps.leading_feature_frame``); else None (the TCP)."""
        if self.actions.admittance is None or not self.actions.admittance.remote_centre:
            return None
        return part_pose[:, :3]

    def nominal_grasp_inverse(self) -> torch.Tensor:
        """``invert_pose(nominal_grasp)`` (the tool frame in the part frame, as the controller knows it), computed
        again only after ``nominal_grasp`` is written (in place, as ``set_instance`` does, or replaced)."""
        grasp, cached = self.nominal_grasp, self._grasp_inverse
        try:
            version = grasp._version
        except RuntimeError:  # an inference-mode tensor counts no writes: nothing can be cached
            return invert_pose(grasp)
        if cached is None or cached[0] is not grasp or cached[1] != version:
            cached = self._grasp_inverse = (grasp, version, invert_pose(grasp))
        return cached[2]

    def tool_target(self, action: torch.Tensor, tcp_pose: Pose) -> Pose:
        """The tool-frame target of an object action: through the nominal grasp, offset by the admittance law."""
        target = self.object_target(action, tcp_pose).raw_pose
        tcp_world = compose_poses(target, self.nominal_grasp_inverse())
        if self.admittance_state is not None:
            offset = self.admittance_state.offset
            tcp_world = apply_admittance_offset(tcp_world, offset, self.compliance_centre(target))
        return Pose(raw_pose=tcp_world)

    def after_control_step(self, wrench: torch.Tensor, tcp_pose: Pose) -> None:
        """Advance the admittance law by one control step under the measured contact ``wrench (B, 6)``, its torque
        about the TCP at ``tcp_pose`` (a wrist sensor's); taken about the compliance centre of the believed part."""
        if self.admittance_state is not None:
            if self.actions.admittance.remote_centre:  # only then is the believed part's pose needed
                centre = self.compliance_centre(self.believed_object_pose(tcp_pose).raw_pose)
                wrench = wrench_about(wrench, tcp_pose.p, centre)
            self.contact_wrench = wrench
            dt = 1.0 / self.control_freq
            self.admittance_state = admittance_step(self.admittance_state, wrench, self.actions.admittance, dt)

    # ------------------------------------------------------------------ measurements
    def velocity(self, part_pose: torch.Tensor) -> torch.Tensor:
        """Linear and angular velocity ``(B, 6)`` of the part (world), from pose differences over the last step."""
        prev = self.prev_pose
        lin = (part_pose[:, :3] - prev[:, :3]) * self.control_freq
        dq = quaternion_multiply(part_pose[:, 3:], quaternion_invert(prev[:, 3:]))
        return torch.cat([lin, quaternion_to_axis_angle(dq) * self.control_freq], dim=1)

    def depth_and_lateral(self, part_pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Depth of the reference point past the entry along the axis, and its distance from the axis (m)."""
        rel = part_pose[:, :3] - self.entry
        depth = (rel * self.insertion_axis).sum(dim=1)
        lateral = torch.linalg.norm(rel - depth[:, None] * self.insertion_axis, dim=1)
        return depth, lateral

    def orientation_error(self, part_pose: torch.Tensor) -> torch.Tensor:
        """Angle (rad) between the part's orientation and its goal orientation."""
        return quaternion_angle(quaternion_multiply(part_pose[:, 3:], quaternion_invert(self.goal_pose[:, 3:])))

    def evaluate(self, part_pose: torch.Tensor) -> dict[str, torch.Tensor]:
        """``success = depth >= success_depth & lateral <= success_lateral & angle <= success_angle``."""
        depth, lateral = self.depth_and_lateral(part_pose)
        angle = self.orientation_error(part_pose)
        success = (depth >= self.success_depth) & (lateral <= self.success_lateral) & (angle <= self.success_angle)
        return dict(success=success, depth=depth, lateral=lateral, angle=angle)

    def shaping_potential(self, part_pose: torch.Tensor) -> torch.Tensor:
        """Potential in [0, 1] of the part's pose relative to its joint.

        Two coarse terms keep a gradient over the whole start distribution (centimetres, tens of degrees):
        ``0.25 * (1 - tanh(lateral / 2 cm))`` and ``0.25 * (1 - tanh(angle / 0.3 rad))`` (angle: part vs goal
        orientation). A fine term pays the descent only when the part is lined up to the clearance's scale:
        ``0.5 * (1 - tanh(lateral / 2 mm + angle / 0.035 rad)) * progress``, with ``progress`` rising linearly from
        the path's start to the success depth.
        """
        depth, lateral = self.depth_and_lateral(part_pose)
        angle = self.orientation_error(part_pose)
        coarse = 0.25 * (1.0 - torch.tanh(lateral / 0.02)) + 0.25 * (1.0 - torch.tanh(angle / 0.3))
        fine = 1.0 - torch.tanh(lateral / 0.002 + angle / 0.035)
        pre = torch.linalg.norm(self.path_poses[:, 0, :3] - self.entry, dim=1)
        progress = ((pre + depth) / (pre + self.success_depth)).clamp(0.0, 1.0)
        return coarse + 0.5 * fine * progress

    def dense_reward(self, part_pose: torch.Tensor, success: torch.Tensor) -> torch.Tensor:
        """Success (10) plus potential-based shaping ``10 * (phi(s') - phi(s))`` (Ng et al. 1999, gamma ~ 1)."""
        phi = self.shaping_potential(part_pose)
        prev = torch.where(torch.isnan(self.potential), phi, self.potential)
        self.potential = phi.clone()
        return 10.0 * success.float() + 10.0 * (phi - prev)


def axis_of(pose: torch.Tensor, local_axis: tuple[float, float, float]) -> torch.Tensor:
    """A frame's local axis ``local_axis`` in the world, for poses ``(B, 7)``."""
    v = torch.tensor(local_axis, dtype=pose.dtype, device=pose.device).expand(len(pose), 3)
    return quaternion_apply(pose[:, 3:], v)
