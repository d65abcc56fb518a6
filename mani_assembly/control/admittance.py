"""Admittance control law: an external wrench offsets the end-effector target through a mass-spring-damper.

A pure module in the style of IsaacLab Factory's ``factory_control.py``: tensors in, tensors out, gains in a config,
no simulator. The env (or a controller) owns the state, measures the wrench and applies the offset; see
:func:`admittance_step` and :func:`apply_admittance_offset`.

The law, per environment, for the 6-D offset ``x = [dp (m), dtheta (rad, rotation vector)]`` of the target::

    M x'' + D x' + K x = F_ext

with ``F_ext = [force (N), torque (N m)]`` the external wrench acting on the held object / tool, expressed in the
world frame, the torque taken about the compliance centre (below), so that the target gives way in the
direction the environment pushes. The gains are scalars (isotropic), so the law commutes with rotations of the world:
the whole observation -> action -> compliance chain stays SE(3)-equivariant. The rotational part treats the rotation
vector as linear coordinates (exact for a fixed axis, first order otherwise; the offset is clamped to small angles).

Integration is semi-implicit (symplectic) Euler with step ``h``::

    x''   = (F_ext - D x' - K x) / M
    x'    <- x' + h x''
    x     <- x + h x'            (the new velocity)

Stability: the update matrix of each axis has determinant ``1 - h D/M`` and trace ``2 - h^2 K/M - h D/M``; both
eigenvalues lie inside the unit circle iff ``h^2 K/M + 2 h D/M < 4``. :func:`admittance_step` refuses a step that
violates it. In closed loop against a contact of stiffness ``k_c`` (as seen through the position controller, in
series with the contact), the offset's effective stiffness is ``K + k_c``: see :func:`max_stable_dt`. The defaults
(natural frequency 10 rad/s, critically damped) are stable on their own for any ``h <= 1/20 s``
(``0.25 + 2 = 2.25 < 4`` at 20 Hz) and, in closed loop, against contacts up to about 3.5 kN/m (70 N m/rad) at 20 Hz
and 4.9 MN/m at 500 Hz: run the layer at the simulation rate when contacts are stiff.

The compliance centre: with ``remote_centre`` the torque is taken about the held part's leading
feature and the offset turns the target about it (:func:`apply_admittance_offset` with a ``centre``), as a
remote-centre-of-compliance wrist does (and as ``compliance_ref_link`` sets it in common ROS Cartesian compliance
controllers): a lateral contact force at the tip then slides the part without turning it, and a contact moment turns
it without swinging the tip sideways.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import torch

from mani_assembly.frames import apply_delta_pose
from mani_assembly.rotations import axis_angle_to_quaternion, quaternion_apply

__all__ = [
    "AdmittanceConfig",
    "AdmittanceState",
    "REMOTE_CENTRE",
    "admittance_step",
    "apply_admittance_offset",
    "check_admittance_stability",
    "max_stable_dt",
    "reset_admittance_state",
    "wrench_about",
    "zero_admittance_state",
]


@dataclass(frozen=True)
class AdmittanceConfig:
    """Gains of the admittance law (SI units). Defaults: natural frequency 10 rad/s, damping ratio 1, per part,
    about the TCP.

    ``damping = 2 * zeta * sqrt(stiffness * mass)``; steady-state offset = wrench / stiffness
    (10 N -> 2 cm with the defaults, but the offset is clamped at 2 cm and 0.2 rad). :data:`REMOTE_CENTRE` is the
    softer alternative about the part's tip that docs/physics.md measures ("A compliance that complies").
    """

    enabled: bool = True
    """False: the offset is always zero (the target is tracked rigidly)."""
    mass_translation: float = 5.0
    """Virtual mass M_t (kg)."""
    damping_translation: float = 100.0
    """Virtual damping D_t (N s/m); 100 = critical for the default M_t, K_t."""
    stiffness_translation: float = 500.0
    """Virtual stiffness K_t (N/m) pulling the offset back to zero."""
    mass_rotation: float = 0.1
    """Virtual rotational inertia M_r (kg m^2)."""
    damping_rotation: float = 2.0
    """Virtual rotational damping D_r (N m s/rad); 2 = critical for the default M_r, K_r."""
    stiffness_rotation: float = 10.0
    """Virtual rotational stiffness K_r (N m/rad)."""
    max_offset_translation: float = 0.02
    """Clamp on the norm of the position offset (m)."""
    max_offset_rotation: float = 0.2
    """Clamp on the norm of the rotation-vector offset (rad)."""
    remote_centre: bool = False
    """True: the compliance centre is the held part's reference point, its leading feature (where it meets the joint
    first), as on a remote-centre-of-compliance device: the torque is taken and the offset turns about it. False:
    about the TCP."""

    def __post_init__(self) -> None:
        for name in ("mass_translation", "mass_rotation", "max_offset_translation", "max_offset_rotation"):
            if not getattr(self, name) > 0:
                raise ValueError(f"AdmittanceConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("damping_translation", "damping_rotation", "stiffness_translation", "stiffness_rotation"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"AdmittanceConfig.{name} must be >= 0, got {getattr(self, name)}")


REMOTE_CENTRE = AdmittanceConfig(stiffness_rotation=1.0, damping_rotation=0.632, remote_centre=True)
"""The remote-centre alternative: 1 N m/rad about the part's tip, critically damped (3.2 rad/s). The rotational
stiffness is ``K_t * L**2`` with ``L = 45 mm`` the tip-to-TCP lever of the FMB grasps: a lateral push at the TCP meets
the same stiffness through the part's turn about its tip as through its slide. Not the default: with it a blind push
passes 0.43 of the pegs (docs/physics.md)."""


class AdmittanceState(NamedTuple):
    """Per-environment state: the offset ``[dp, dtheta]`` and its rate, both ``(B, 6)``."""

    offset: torch.Tensor
    velocity: torch.Tensor


def zero_admittance_state(
    num_envs: int, device: torch.device | str | None = None, dtype: torch.dtype = torch.float32
) -> AdmittanceState:
    """The rest state (no offset, no motion)."""
    zeros = torch.zeros(num_envs, 6, device=device, dtype=dtype)
    return AdmittanceState(zeros, zeros.clone())


def reset_admittance_state(state: AdmittanceState, env_idx: torch.Tensor) -> AdmittanceState:
    """A copy of ``state`` with the environments ``env_idx`` (indices or a boolean mask) back at rest."""
    offset, velocity = state.offset.clone(), state.velocity.clone()
    offset[env_idx] = 0
    velocity[env_idx] = 0
    return AdmittanceState(offset, velocity)


def _stability_value(mass: float, damping: float, stiffness: float, dt: float) -> float:
    """``h^2 K/M + 2 h D/M``; the step is stable iff this is < 4."""
    return dt * dt * stiffness / mass + 2.0 * dt * damping / mass


def max_stable_dt(
    cfg: AdmittanceConfig, contact_stiffness: float = 0.0, contact_rotational_stiffness: float = 0.0
) -> float:
    """Largest step (s) for which the integration is stable, alone or in closed loop with a contact.

    In closed loop the measured wrench itself depends on the offset (``F = -k_c x`` for a contact that the position
    controller presses into), which adds ``contact_stiffness`` (N/m) and ``contact_rotational_stiffness`` (N m/rad)
    to the virtual stiffnesses. Delays and the tracking lag of the robot shrink the bound further: keep a margin.
    """
    bounds = []
    for mass, damping, stiffness in (
        (cfg.mass_translation, cfg.damping_translation, cfg.stiffness_translation + contact_stiffness),
        (cfg.mass_rotation, cfg.damping_rotation, cfg.stiffness_rotation + contact_rotational_stiffness),
    ):
        a, b = stiffness / mass, 2.0 * damping / mass  # stable iff a h^2 + b h < 4
        if a == 0:
            bounds.append(math.inf if b == 0 else 4.0 / b)
        else:
            bounds.append((-b + math.sqrt(b * b + 16.0 * a)) / (2.0 * a))
    return min(bounds)


def check_admittance_stability(cfg: AdmittanceConfig, dt: float) -> None:
    """Raise ``ValueError`` if the semi-implicit Euler step ``dt`` is unstable for the gains of ``cfg``."""
    if not dt > 0:
        raise ValueError(f"admittance dt must be > 0 s, got {dt}")
    for part, mass, damping, stiffness in (
        ("translation", cfg.mass_translation, cfg.damping_translation, cfg.stiffness_translation),
        ("rotation", cfg.mass_rotation, cfg.damping_rotation, cfg.stiffness_rotation),
    ):
        value = _stability_value(mass, damping, stiffness, dt)
        if not value < 4.0:
            raise ValueError(
                f"admittance {part} gains are unstable at dt={dt:g} s: dt^2 K/M + 2 dt D/M = {value:.3g} must be < 4 "
                f"(M={mass:g}, D={damping:g}, K={stiffness:g}); largest stable dt is {max_stable_dt(cfg):.3g} s"
            )


def _clamp_norm(
    offset: torch.Tensor, velocity: torch.Tensor, limit: float | torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Project ``offset`` (..., 3) onto the ball of radius ``limit`` (broadcast); drop the outward velocity there."""
    norm = torch.linalg.vector_norm(offset, dim=-1, keepdim=True)
    outside = norm > limit
    direction = offset / norm.clamp_min(1e-12)
    outward = (velocity * direction).sum(-1, keepdim=True).clamp_min(0.0)
    offset = torch.where(outside, direction * limit, offset)
    velocity = torch.where(outside, velocity - outward * direction, velocity)
    return offset, velocity


def admittance_step(state: AdmittanceState, wrench: torch.Tensor, cfg: AdmittanceConfig, dt: float) -> AdmittanceState:
    """One semi-implicit Euler step of ``M x'' + D x' + K x = wrench``; ``wrench`` is ``(B, 6)`` [N, N m], world frame.

    The offset norms are clamped to ``cfg.max_offset_*`` (the outward velocity is removed there, so there is no
    wind-up). With ``cfg.enabled == False`` the state returned is at rest. Raises ``ValueError`` if ``dt`` is
    unstable for the gains (see the module docstring).
    """
    if wrench.ndim != 2 or wrench.shape[-1] != 6:
        raise ValueError(f"wrench must have shape (B, 6) [force (N), torque (N m)], got {tuple(wrench.shape)}")
    if not cfg.enabled:
        zeros = torch.zeros_like(state.offset)
        return AdmittanceState(zeros, zeros.clone())
    check_admittance_stability(cfg, dt)
    # translation and rotation as the two rows of (B, 2, 3): one batched update, one batched clamp
    mass, damping, stiffness, limit = _gains(cfg, state.offset.dtype, state.offset.device)
    x, v = state.offset.reshape(-1, 2, 3), state.velocity.reshape(-1, 2, 3)
    acc = (wrench.to(state.offset.dtype).reshape(-1, 2, 3) - damping * v - stiffness * x) / mass
    v = v + dt * acc
    x, v = _clamp_norm(x + dt * v, v, limit)
    return AdmittanceState(x.reshape(-1, 6), v.reshape(-1, 6))


@functools.lru_cache(maxsize=16)
def _gains(cfg: AdmittanceConfig, dtype: torch.dtype, device: torch.device) -> tuple[torch.Tensor, ...]:
    """``(mass, damping, stiffness, offset limit)``, each ``(2, 1)``: the translation row, then the rotation row."""
    rows = (
        (cfg.mass_translation, cfg.mass_rotation),
        (cfg.damping_translation, cfg.damping_rotation),
        (cfg.stiffness_translation, cfg.stiffness_rotation),
        (cfg.max_offset_translation, cfg.max_offset_rotation),
    )
    return tuple(torch.tensor(r, dtype=dtype, device=device).reshape(2, 1) for r in rows)


def apply_admittance_offset(
    target_pose: torch.Tensor, offset: torch.Tensor, centre: torch.Tensor | None = None
) -> torch.Tensor:
    """The end-effector target ``(B, 7)`` moved by the offset ``(B, 6)`` of the compliance centre (world).

    ``centre (B, 3)`` is the point the offset moves and turns about (None: the target's own origin):
    ``p' = c + dp + R(dtheta) (p - c)``, ``q' = exp(dtheta) * q``. With the centre at the held part's leading point
    (a remote centre of compliance) a turn of the offset does not swing that point sideways.
    """
    moved = apply_delta_pose(target_pose, offset)
    if centre is None:
        return moved
    lever = target_pose[:, :3] - centre
    turned = quaternion_apply(axis_angle_to_quaternion(offset[:, 3:]), lever)
    return torch.cat([centre + offset[:, :3] + turned, moved[:, 3:]], dim=1)


def wrench_about(wrench: torch.Tensor, reference: torch.Tensor, point: torch.Tensor) -> torch.Tensor:
    """The wrench ``(B, 6)`` measured about ``reference (B, 3)``, taken about ``point (B, 3)`` instead:
    the force is unchanged, the torque loses the moment of the force about the new point
    (``tau_p = tau_r - (p - r) x f``)."""
    force, torque = wrench[:, :3], wrench[:, 3:]
    return torch.cat([force, torque - torch.linalg.cross(point - reference, force, dim=1)], dim=1)
