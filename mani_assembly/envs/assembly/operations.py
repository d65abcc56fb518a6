"""The operations of an ``Assembly-v1`` script, each an explicit state of the episode.

:func:`~mani_assembly.envs.assembly.script.compile_script` turns a plan into a flat list of operations; the env runs
them one at a time. The running operation is an :class:`OperationRun`: it is started once, then, every control step,
it sets the arms' joint targets before the physics (:meth:`~OperationRun.command`) and reads the outcome after it
(:meth:`~OperationRun.after_control_step`). It ends with ``env.advance()`` (the next operation starts) or with
``env.fail(reason, detail)`` (the episode ends). The episode's state (joint and finger targets, grasps, welds, what
each arm carries) stays on the env, where the observations and the report read it; ``env`` is the running
``AssemblyEnv`` (typed as its ManiSkill base: the env imports this module, not the other way round).
"""

from __future__ import annotations

import numpy as np
import sapien
import torch
import trimesh
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.utils.structs.pose import Pose

from mani_assembly.envs.assembly.script import HOLDER, INSERTER, REHOLD, ROLES, Operation, joint_targets
from mani_assembly.envs.assembly_step import SUCCESS_ANGLE_DEG, SUCCESS_LATERAL
from mani_assembly.envs.insertion.arms import GRIPPER_LOW
from mani_assembly.frames import matrix_pose, mean_pose, pose_matrix
from mani_assembly.plans import rotation_angle
from mani_assembly.plans.steps import step_anchors, step_scene
from mani_assembly.protocol import REGRASP_OPEN_M, SEAT_TOLERANCE_M
from mani_assembly.sim.attach import detach, rigid_attach, set_gravity
from mani_assembly.sim.config import SIM_FREQ
from mani_assembly.sim.contacts import contact_wrench, touching

TRANSIT_STEP = 0.06  # rad per control step (1.5 rad/s at 25 Hz) for free motions
CONTACT_STEP = 0.015  # rad per control step near the parts: approach, lift
SLOW_SEGMENTS = ("approach", "lift", REHOLD)
SETTLE_STEPS = 12  # control steps a motion may take to come to rest at its last target
CORNER_RAD = 0.02  # joint error at which a motion held at a corner of its path goes on
CORNER_WAIT_STEPS = 8  # most control steps a motion is held at one corner
ARRIVED_RAD = 0.01  # joint error at which a motion has arrived
BLOCKED_RAD = 0.05  # joint error after settling that means the arm was stopped by a collision
GRASP_STEPS = (6, 25)  # fewest and most control steps the fingers close for (from wide open: 25)
RELEASE_STEPS = 8
RETREAT_M = 0.05
RETREAT_STEPS = 30  # the retreat's share of the time limit
TRANSIT_CHECK_EVERY = 2  # control steps between the contact checks of a transit (moves and the retreat)
LOCK_ROT_STIFFNESS = 1e6  # N m / rad
"""The rotation stiffness of the grasps' and the welds' locks, 100 times the step tasks' (``sim/attach.py``):
under gravity, with 1e4, PhysX let the chain hand - part - sub-assembly turn: the drone's arms hung 0.9-1.0 deg off
their seats by step 3, its hub hung from the inserting hand while the holding arm regrasped, and the next insertion
stalled 4-6 mm off the axis (0/20 at zero error); with 1e6 the welds stay within 0.01 deg."""
FINGER_EASE_M = 0.003  # each finger backs off this much once the grasp is locked


def script_time_limit(script: list[Operation], insertion_horizon: int) -> int:
    """Control steps a whole script may take before ``timeout``: twice its motions (at the slow rate, plus settling),
    closings, releases, retreat and every insertion's horizon."""
    per_kind = {
        "grasp": GRASP_STEPS[1],
        "release": RELEASE_STEPS,
        "insert": insertion_horizon,
        "retreat": RETREAT_STEPS,
    }
    n = 0
    for op in script:
        if op.kind == "move":
            targets, corners = joint_targets(op.q, CONTACT_STEP)
            n += len(targets) + SETTLE_STEPS + CORNER_WAIT_STEPS * len(corners)
        n += per_kind.get(op.kind, 0)
    return 2 * n


class OperationRun:
    """One operation in progress on ``env``; ``steps`` counts its control steps so far."""

    def __init__(self, env: BaseEnv, op: Operation):
        self.env, self.op = env, op
        self.arm = ROLES.index(op.arm)
        self.steps = 0

    def start(self) -> None:
        """Set up the operation (the env has made it current)."""

    def command(self, action: torch.Tensor | None) -> None:
        """Set this control step's targets before the physics runs (``action``: the user's, during insertions)."""

    def after_control_step(self) -> None:
        """Read the physics step's outcome; end the operation or the episode when it says so."""
        raise NotImplementedError


class Move(OperationRun):
    """Follow a plan segment's joint path: interpolated targets, held at each corner of the path until the arm is
    there (:data:`CORNER_RAD`, at most :data:`CORNER_WAIT_STEPS`), a contact check every ``TRANSIT_CHECK_EVERY``
    steps, done once the arm arrives (or settles) at the end; an arm stopped short of it was blocked by a collision."""

    def start(self) -> None:
        env, op = self.env, self.op
        max_step = CONTACT_STEP if op.segment in SLOW_SEGMENTS else TRANSIT_STEP
        holder_in_step = op.step >= 0 and op.arm == "holder"
        q = op.q
        if env.regrasp_at_part and holder_in_step and op.segment == "approach":
            q = moved_with_the_subassembly(env, op)
        self.follow(*joint_targets(q, max_step, start=env.q_target[self.arm]))
        if env.carried[self.arm] is None:  # empty-handed: the plan's opening, or wider to regrasp (wide_regrasp)
            regrasp = env.wide_regrasp and holder_in_step
            env.finger_target[self.arm] = max(REGRASP_OPEN_M, op.finger_opening_m) if regrasp else op.finger_opening_m

    def follow(self, targets: np.ndarray, corners=()) -> None:
        """Drive the arm through ``targets`` (``(K, 7)``), held at the target indices in ``corners``."""
        self.targets, self.corners = targets, set(np.asarray(corners).tolist())
        self.cursor, self.waited, self.settled = 0, 0, 0  # the target commanded; steps held there; steps at the end

    def command(self, action: torch.Tensor | None) -> None:
        self.env.q_target[self.arm] = self.targets[self.cursor]

    def after_control_step(self) -> None:
        env, op = self.env, self.op
        if self.steps % TRANSIT_CHECK_EVERY == 0:
            env.transit.check(op)
            if env.failure is not None:
                return
        if self.cursor < len(self.targets) - 1:
            at_corner = self.cursor in self.corners and self.waited < CORNER_WAIT_STEPS
            if at_corner and np.abs(env.arm_q(self.arm) - self.targets[self.cursor]).max() > CORNER_RAD:
                self.waited += 1
                return
            self.cursor, self.waited = self.cursor + 1, 0
            return
        self.settled += 1
        error = float(np.abs(env.arm_q(self.arm) - self.targets[-1]).max())
        if error > ARRIVED_RAD and self.settled <= SETTLE_STEPS:
            return
        if error > BLOCKED_RAD:
            return env.fail("collision_in_transit", f"{op.arm} {op.segment} stopped {error:.3f} rad short")
        self.arrived()
        env.transit.check_waiting_parts()
        if env.failure is None:
            env.advance()

    def arrived(self) -> None:
        """At the target: a lift that took the moving part out of its fixture gets the step's physical error."""
        env, op = self.env, self.op
        lifted = op.segment == "lift" and op.arm == "inserter" and env.carried[self.arm] is not None
        if lifted and env.noise_mode != "observation":  # a physical error: in_hand, hidden
            shift_grasp(env, *env.noise[op.step])


class Retreat(Move):
    """After the last release: the inserting tool backs ``RETREAT_M`` along its own -z, away from the part it let go;
    then every part's final error against its assembled pose."""

    def start(self) -> None:
        env = self.env
        tcp = env.arms[INSERTER].tcp.pose
        q = env.arms[INSERTER].robot.get_qpos()
        targets = []
        for s in np.linspace(0.0, 1.0, 11)[1:]:
            back = Pose.create_from_pq(torch.tensor([[0.0, 0.0, -RETREAT_M * s]]))
            q_arm = env.inserter_driver.arm_ik_solve(tcp * back, q)
            q = torch.cat([q_arm, q[:, 7:]], dim=1)
            targets.append(q_arm[0].cpu().numpy())
        self.follow(np.stack(targets))

    def arrived(self) -> None:
        self.env.final_errors = final_errors(self.env)


class Grasp(OperationRun):
    """Close the fingers on the part; once they stop (or time is up), both must touch it, and the grasp locks rigidly
    where the part really is in the hand."""

    def start(self) -> None:
        self.env.finger_target[self.arm] = GRIPPER_LOW

    def after_control_step(self) -> None:
        env, op, arm = self.env, self.op, self.arm
        low, high = GRASP_STEPS
        if self.steps < low:
            return
        fingers = env.arms[arm].robot.get_qvel()[0, 7:].abs().max()
        if float(fingers) > 1e-3 and self.steps < high:
            return
        part = env.parts[op.part]
        touched = touching(env.scene, part._objs[0], env.finger_entities[arm])
        opening = float(env.arms[arm].robot.get_qpos()[0, 7:].sum())
        if len(touched) < 2:
            return env.fail(
                "grasp_missed",
                f"{op.arm} closed to {opening * 1e3:.1f} mm on {op.part} (planned {op.width_m * 1e3:.1f} mm), "
                f"{len(touched)} finger(s) touching",
            )
        tcp = env.arms[arm].tcp
        if not env.carried_gravity:
            set_gravity(part, False)
        env.grips[arm] = rigid_attach(
            env.scene, tcp, part, (tcp.pose.inv() * part.pose).sp, rotation_stiffness=LOCK_ROT_STIFFNESS
        )
        if arm == INSERTER:  # what the controller will believe: the grasp as it closed on the located part
            env.closed_grasp = (part.pose.inv() * tcp.pose).raw_pose.clone()
        env.carried[arm] = op.part
        # the fingers ease off to just clear the part: their squeeze would fight the locked joint (PhysX then lets the
        # part creep in the hand under fast motions, measured ~1 deg over one transfer)
        env.finger_target[arm] = float(env.arms[arm].robot.get_qpos()[0, 7:].max()) + FINGER_EASE_M
        env.advance()


class Release(OperationRun):
    """Let go of the carried part and open the fingers for ``RELEASE_STEPS`` control steps."""

    def start(self) -> None:
        env = self.env
        if env.grips[self.arm] is not None:
            detach(env.grips[self.arm])
        env.grips[self.arm], env.carried[self.arm] = None, None
        env.finger_target[self.arm] = self.op.finger_opening_m

    def after_control_step(self) -> None:
        if self.steps >= RELEASE_STEPS:
            self.env.advance()


class Insert(OperationRun):
    """The user's insertion: each action, an object delta pose, becomes the inserting arm's joint target (through
    the insertion core and the arm's IK); seated, the part is welded to the sub-assembly and the arm holds where it
    is; ``insertion_horizon`` control steps without that fail the episode with ``insertion_stuck``."""

    def start(self) -> None:
        set_insertion_instance(self.env, self.op.step, nominal=False)
        self.env.insertion_started = True

    def command(self, action: torch.Tensor | None) -> None:
        env = self.env
        if action is not None:
            q = env.inserter_driver.arm_ik_solve(env.tool_target_of(action), env.arms[INSERTER].robot.get_qpos())
            env.q_target[INSERTER] = q[0].cpu().numpy()

    def after_control_step(self) -> None:
        env, step = self.env, self.env.plan.steps[self.op.step]
        tcp = env.arms[INSERTER].tcp.pose
        wrench = contact_wrench(env.scene, env.moving, tcp.p, 1.0 / SIM_FREQ, env.robot_entities[INSERTER])
        env.insertion.after_control_step(wrench, tcp)
        if env.follow_held:
            held_now = env.parts[step.held].pose
            env.insertion.move_instance(held_now * env.held_at.inv())  # the joint moves with the sub-assembly
            env.held_at = held_now
        result = env.insertion.evaluate(env.moving.pose.raw_pose)
        if bool(result["success"][0]):
            weld(env, step)
            # the arm holds where the part seated, not where the last action asked: resisted by the holding arm, that
            # command stood up to 25 mm ahead, and once the holder let go to regrasp, the drone's hub jumped there
            env.q_target[INSERTER] = env.arm_q(INSERTER)
            short = 1e3 * (env.engaged - float(result["depth"][0]))
            env.step_results[step.index].update(
                success=True, reason=None, control_steps=self.steps, depth_short_mm=round(short, 3)
            )
            env.advance()
        elif self.steps >= env.insertion_horizon:
            d, lat = 1e3 * float(result["depth"][0]), 1e3 * float(result["lateral"][0])
            need = 1e3 * float(env.insertion.success_depth[0])
            env.fail("insertion_stuck", f"depth {d:.1f} mm of {need:.1f}, lateral {lat:.1f} mm")


OPERATION_RUNS: dict[str, type[OperationRun]] = {
    "move": Move,
    "retreat": Retreat,
    "grasp": Grasp,
    "release": Release,
    "insert": Insert,
}
"""The state class of each operation kind of :class:`~mani_assembly.envs.assembly.script.Operation`."""


def part_offset(env: BaseEnv, part: str) -> np.ndarray:
    """The rigid motion (4x4, world) from where the plan has ``part``, assembled, to where it really is: what the
    seated errors and the arms' sag under the sub-assembly's weight have moved it by."""
    planned = env.assembled_pose[part] @ env.part_models.frame_in_cad[part]
    return pose_matrix(env.parts[part].pose) @ np.linalg.inv(planned)


def moved_with_the_subassembly(env: BaseEnv, op: Operation) -> np.ndarray:
    """The holding arm's regrasp approach ``op`` with every waypoint's tool pose carried by the :func:`part_offset`
    of the step's held part, solved back to joints from the planned ones: the approach made where the sub-assembly is
    (``regrasp_at_part``; the ``rehold`` move then takes the sub-assembly to its planned pose).

    Without it, the stool's stretcher, a rod through two legs, seated 1-2 mm deeper than planned, the regrasp at the
    plan's joints closed on it 1-2 mm off along the rod, and the next leg, seated, met the holding fingers (9 of 20
    rollouts stalled there)."""
    ik = env.holder_driver.ik
    base = pose_matrix(env.arms[HOLDER].robot.pose)
    local = np.linalg.inv(base) @ part_offset(env, env.plan.steps[op.step].held) @ base
    q = np.array(op.q, dtype=np.float64)
    for k in range(len(q)):
        q[k] = ik.solve(local @ ik.fk(q[k]), q[k]).q
    return q


def set_insertion_instance(env: BaseEnv, index: int, nominal: bool) -> None:
    """Hand step ``index`` to the insertion core: the goal from where the parts that locate it really are (the mean
    of the goals each one implies, ``plans.steps.step_anchors``; or, before any part is held, from the plan), the
    grasp as it closed as the controller's belief (under ``"observation"`` with the step's error), the measured
    grasp as the truth."""
    step = env.plan.steps[index]
    spec = step_scene(str(env.plan.path), index, env.preset)
    moving_goal = spec.goal
    if nominal:
        goal = moving_goal
    else:  # where each anchor says the joint is, averaged (a top beam on two posts: between them)
        anchors = step_anchors(str(env.plan.path), index, env.preset)
        goal = mean_pose([part_offset(env, anchor) @ moving_goal for anchor in anchors])
    engaged = spec.engaged_m
    pre = max(0.005, float(step.insertion_length_m) - engaged)
    f32 = dict(dtype=torch.float32, device=env.device)
    idx = torch.zeros(1, dtype=torch.long)
    error = np.zeros((2, 3))
    if not nominal and env.noise_mode == "observation":
        error = np.stack(env.noise[index])
    env.insertion.set_instance(
        idx,
        torch.as_tensor(matrix_pose(goal), **f32)[None],
        torch.as_tensor(-goal[:3, 2], **f32)[None],
        torch.tensor([engaged], **f32),
        torch.tensor([pre], **f32),
        torch.tensor([pre], **f32),
        env.closed_grasp if not nominal else torch.as_tensor(matrix_pose(spec.tcp_in_part), **f32)[None],
        torch.as_tensor(error[:1], **f32),
        torch.as_tensor(error[1:], **f32),
    )
    env.insertion.success_depth[:] = max(1e-4, engaged - SEAT_TOLERANCE_M)
    env.engaged = engaged
    env.insertion.success_lateral[:] = SUCCESS_LATERAL
    env.insertion.success_angle[:] = np.deg2rad(SUCCESS_ANGLE_DEG)
    env.moving = env.parts[step.moving]
    if not nominal:
        tcp = env.arms[INSERTER].tcp.pose
        env.insertion.true_grasp[:] = (tcp.inv() * env.moving.pose).raw_pose
        env.insertion.reset_motion(idx, tcp, env.moving.pose)
        env.held_at = env.parts[step.held].pose


def shift_grasp(env: BaseEnv, translation: np.ndarray, rotation: np.ndarray) -> None:
    """Shift the inserting grasp by a pose error (tool frame: a translation and a rotation vector), the part now
    clear of its fixture."""
    if not np.any(translation) and not np.any(rotation):
        return
    error = np.eye(4)
    axis = rotation if np.any(rotation) else [0, 0, 1]
    error[:3, :3] = trimesh.transformations.rotation_matrix(np.linalg.norm(rotation), axis)[:3, :3]
    error[:3, 3] = translation
    joint = env.grips[INSERTER]._objs[0]
    in_tcp = joint.get_pose_in_parent().to_transformation_matrix()
    joint.set_pose_in_parent(sapien.Pose(error @ in_tcp))


def weld(env: BaseEnv, step) -> None:
    """The seated part joins the sub-assembly where it stands: locked to the part the holding arm holds."""
    held, moving = env.parts[step.held], env.parts[step.moving]
    env.welds[step.moving] = rigid_attach(
        env.scene, held, moving, (held.pose.inv() * moving.pose).sp, rotation_stiffness=LOCK_ROT_STIFFNESS
    )


def final_errors(env: BaseEnv) -> dict[str, dict[str, float]]:
    """Every part's error (mm, deg) against its assembled pose relative to the first part: the carried-over error."""
    first = env.plan.first_part
    assembled = {name: m @ env.part_models.frame_in_cad[name] for name, m in env.assembled_pose.items()}
    ref_now = pose_matrix(env.parts[first].pose)
    errors = {}
    for name, actor in env.parts.items():
        now = pose_matrix(actor.pose)
        want = ref_now @ np.linalg.inv(assembled[first]) @ assembled[name]
        rel = np.linalg.inv(want) @ now
        errors[name] = {
            "position_mm": float(np.linalg.norm(rel[:3, 3]) * 1e3),
            "angle_deg": float(np.degrees(rotation_angle(rel))),
        }
    return errors


__all__ = [
    "LOCK_ROT_STIFFNESS",
    "OPERATION_RUNS",
    "OperationRun",
    "script_time_limit",
    "set_insertion_instance",
]
