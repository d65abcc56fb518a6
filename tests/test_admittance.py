"""The admittance law without a simulator: a position-controlled point-mass tool pushing into a stiff wall."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply, quaternion_to_matrix

from mani_assembly.control import (
    REMOTE_CENTRE,
    AdmittanceConfig,
    AdmittanceState,
    admittance_step,
    apply_admittance_offset,
    check_admittance_stability,
    max_stable_dt,
    reset_admittance_state,
    wrench_about,
    zero_admittance_state,
)

F64 = torch.float64

# The wall scenario: a 1 kg tool held by a critically damped PD position controller (5 kN/m) pushes into a wall
# modelled as a stiff, lightly damped spring (100 kN/m, 200 N s/m). The commanded target ramps at 5 cm/s from 1 cm
# before the wall to 1 cm behind its surface, then holds. Seen from the target, the controller and the wall are two
# springs in series.
TOOL_MASS = 1.0
TOOL_KP = 5000.0
WALL_K = 1e5
WALL_C = 200.0
PUSH_DEPTH = 0.01
SERIES_K = 1.0 / (1.0 / TOOL_KP + 1.0 / WALL_K)  # 4762 N/m


def _push_against_wall(cfg: AdmittanceConfig, dt_ctrl: float, n_envs: int = 4, duration: float = 2.0) -> torch.Tensor:
    """Contact-force magnitude (N) at every physics substep, ``(T, n_envs)``; each env pushes in its own direction."""
    g = torch.Generator().manual_seed(0)
    normal = torch.nn.functional.normalize(torch.randn(n_envs, 3, generator=g, dtype=F64), dim=-1)
    dt_sim = 1.0 / 2000.0
    kd = 2.0 * math.sqrt(TOOL_KP * TOOL_MASS)
    x = -0.01 * normal
    v = torch.zeros_like(x)
    contact = torch.zeros_like(x)
    state = zero_admittance_state(n_envs, dtype=F64)
    history = []
    for k in range(round(duration / dt_ctrl)):
        commanded = min(-0.01 + 0.05 * k * dt_ctrl, PUSH_DEPTH) * normal
        # The sensed wrench is the contact force on the tool at the control instant (no torque: a point contact
        # through the TCP).
        state = admittance_step(state, torch.cat([contact, torch.zeros_like(contact)], -1), cfg, dt_ctrl)
        target = commanded + state.offset[:, :3]
        for _ in range(round(dt_ctrl / dt_sim)):
            depth = (x * normal).sum(-1, keepdim=True)
            speed = (v * normal).sum(-1, keepdim=True)
            magnitude = torch.where(depth > 0, (WALL_K * depth + WALL_C * speed).clamp_min(0), torch.zeros_like(depth))
            contact = -magnitude * normal
            force = TOOL_KP * (target - x) - kd * v + contact
            v = v + dt_sim * force / TOOL_MASS
            x = x + dt_sim * v
            history.append(magnitude[:, 0])
    return torch.stack(history)


# ---------------------------------------------------------------------------------------------------------------
# The wall
# ---------------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rigid_push() -> torch.Tensor:
    return _push_against_wall(AdmittanceConfig(enabled=False), 1 / 100)


@pytest.mark.parametrize("dt_ctrl", [1 / 500, 1 / 100])
def test_wall_force_is_bounded_settles_and_is_smaller_than_without_admittance(
    dt_ctrl: float, rigid_push: torch.Tensor
) -> None:
    cfg = AdmittanceConfig()
    force = _push_against_wall(cfg, dt_ctrl)
    settled = force[-1000:]  # last 0.5 s
    # Steady state: F = K_s (depth - F / K_adm)  ->  F = K_s K_adm / (K_s + K_adm) * depth = 4.52 N  (K_adm depth = 5 N)
    expected = SERIES_K * cfg.stiffness_translation / (SERIES_K + cfg.stiffness_translation) * PUSH_DEPTH
    assert expected == pytest.approx(4.525, abs=1e-3)
    torch.testing.assert_close(settled.mean(0), torch.full((4,), expected, dtype=F64), rtol=1e-3, atol=0)
    assert float(settled.max() - settled.min()) < 1e-3  # settled: no ringing left
    assert float(settled.max()) <= cfg.stiffness_translation * PUSH_DEPTH  # at or below the K_adm * dX level
    assert float(force.max()) < 16.0  # measured transient peak: 14.4 N (500 Hz), 14.6 N (100 Hz)
    # The same push, tracked rigidly: the full series stiffness, 47.6 N, more than ten times as much.
    rigid_settled = rigid_push[-1000:]
    torch.testing.assert_close(
        rigid_settled.mean(0), torch.full((4,), SERIES_K * PUSH_DEPTH, dtype=F64), rtol=1e-3, atol=0
    )
    assert float(rigid_settled.mean()) > 10 * float(settled.mean())
    assert float(rigid_push.max()) > 3 * float(force.max())
    # Isotropy: every push direction gives the same force.
    torch.testing.assert_close(force.max(0).values, force.max(0).values[:1].expand(4), rtol=1e-6, atol=0)


def test_closed_loop_stability_bound_predicts_the_wall_at_20_hz() -> None:
    """At 20 Hz the default gains are stable alone but not against this 4.8 kN/m contact (max_stable_dt says 45 ms);
    a heavier virtual mass chosen with max_stable_dt settles to the same force."""
    default = AdmittanceConfig()
    assert max_stable_dt(default) > 1 / 20 > max_stable_dt(default, contact_stiffness=SERIES_K)
    force = _push_against_wall(default, 1 / 20)[-1000:]
    assert float(force.max() - force.min()) > 5.0  # keeps oscillating (the clamp bounds it)

    heavy = dataclasses.replace(default, mass_translation=20.0, damping_translation=2 * math.sqrt(500.0 * 20.0))
    assert max_stable_dt(heavy, contact_stiffness=SERIES_K) > 1.5 / 20
    force = _push_against_wall(heavy, 1 / 20)[-1000:]
    assert float(force.max() - force.min()) < 0.05
    assert float(force.mean()) == pytest.approx(4.525, rel=2e-3)


# ---------------------------------------------------------------------------------------------------------------
# The law
# ---------------------------------------------------------------------------------------------------------------


def _run(cfg: AdmittanceConfig, wrench: torch.Tensor, steps: int, dt: float = 1 / 100, state=None) -> AdmittanceState:
    state = state if state is not None else zero_admittance_state(wrench.shape[0], dtype=wrench.dtype)
    for _ in range(steps):
        state = admittance_step(state, wrench, cfg, dt)
    return state


# The law's properties on gains with one time constant (10 rad/s) in both rows, so a few seconds settle them.
TEN_RAD_S = AdmittanceConfig()


@pytest.mark.parametrize("cfg", [AdmittanceConfig(), REMOTE_CENTRE], ids=["default", "remote_centre"])
def test_shipped_gains_are_critically_damped_and_stable_at_20_hz(cfg: AdmittanceConfig) -> None:
    for mass, damping, stiffness in (
        (cfg.mass_translation, cfg.damping_translation, cfg.stiffness_translation),
        (cfg.mass_rotation, cfg.damping_rotation, cfg.stiffness_rotation),
    ):
        assert damping == pytest.approx(2.0 * math.sqrt(stiffness * mass), rel=1e-3)
    assert max_stable_dt(cfg) > 1 / 20


def test_zero_wrench_gives_zero_offset_and_offsets_decay_to_zero() -> None:
    cfg = TEN_RAD_S
    state = _run(cfg, torch.zeros(3, 6, dtype=F64), 100)
    assert torch.equal(state.offset, torch.zeros(3, 6, dtype=F64)) and torch.equal(state.velocity, state.offset)
    start = AdmittanceState(
        torch.tensor([[0.01, -0.005, 0.002, 0.1, 0.0, -0.05]], dtype=F64), torch.zeros(1, 6, dtype=F64)
    )
    state = _run(cfg, torch.zeros(1, 6, dtype=F64), 300, state=start)  # 3 s = 30 time constants
    assert float(state.offset.abs().max()) < 1e-9


def test_steady_state_offset_is_wrench_over_stiffness() -> None:
    cfg = TEN_RAD_S
    wrench = torch.tensor([[2.0, -1.0, 0.5, 0.3, 0.1, -0.2]], dtype=F64)  # N, N m (inside the clamps)
    state = _run(cfg, wrench, 400)
    expected = torch.cat([wrench[:, :3] / cfg.stiffness_translation, wrench[:, 3:] / cfg.stiffness_rotation], -1)
    torch.testing.assert_close(state.offset, expected, atol=1e-9, rtol=0)
    # Critically damped: the step response never overshoots.
    state, peak = zero_admittance_state(1, dtype=F64), torch.zeros(1, 6, dtype=F64)
    for _ in range(400):
        state = admittance_step(state, wrench, cfg, 1 / 100)
        peak = torch.maximum(peak, state.offset / expected)
    assert float(peak.max()) <= 1.0 + 1e-9


def test_symmetry_sign_rotation_and_independence() -> None:
    g = torch.Generator().manual_seed(3)
    cfg = AdmittanceConfig()
    wrench = torch.randn(16, 6, generator=g, dtype=F64) * torch.tensor([3, 3, 3, 0.3, 0.3, 0.3], dtype=F64)
    base = _run(cfg, wrench, 50).offset
    torch.testing.assert_close(_run(cfg, -wrench, 50).offset, -base, atol=1e-15, rtol=0)  # odd
    q = torch.nn.functional.normalize(torch.randn(16, 4, generator=g, dtype=F64), dim=-1)
    rotated = torch.cat([quaternion_apply(q, wrench[:, :3]), quaternion_apply(q, wrench[:, 3:])], -1)
    expected = torch.cat([quaternion_apply(q, base[:, :3]), quaternion_apply(q, base[:, 3:])], -1)
    torch.testing.assert_close(_run(cfg, rotated, 50).offset, expected, atol=1e-12, rtol=0)  # isotropic
    force_only, torque_only = wrench.clone(), wrench.clone()
    force_only[:, 3:] = 0
    torque_only[:, :3] = 0
    assert torch.equal(_run(cfg, force_only, 50).offset[:, 3:], torch.zeros(16, 3, dtype=F64))  # decoupled
    assert torch.equal(_run(cfg, torque_only, 50).offset[:, :3], torch.zeros(16, 3, dtype=F64))
    # Batched: an env's offset depends only on its own wrench.
    torch.testing.assert_close(_run(cfg, wrench[5:6], 50).offset, base[5:6], atol=1e-15, rtol=0)


def test_clamp_holds_the_limit_without_wind_up() -> None:
    cfg = AdmittanceConfig()
    wrench = torch.tensor([[300.0, 400.0, 0.0, 0.0, 0.0, 50.0]], dtype=F64)  # 500 N -> 1 m unclamped; 50 N m -> 5 rad
    state = _run(cfg, wrench, 200)
    assert float(state.offset[:, :3].norm()) == pytest.approx(cfg.max_offset_translation, rel=1e-12)
    assert float(state.offset[:, 3:].norm()) == pytest.approx(cfg.max_offset_rotation, rel=1e-12)
    torch.testing.assert_close(state.offset[0, :2] / state.offset[0, :2].norm(), torch.tensor([0.6, 0.8], dtype=F64))
    assert float((state.velocity[:, :3] * state.offset[:, :3]).sum()) <= 1e-12  # no outward velocity stored
    released = admittance_step(state, torch.zeros_like(wrench), cfg, 1 / 100)
    assert float(released.offset[:, :3].norm()) < cfg.max_offset_translation  # comes back at once
    assert float(released.offset[:, 3:].norm()) < cfg.max_offset_rotation


def test_disabled_gives_no_offset() -> None:
    cfg = AdmittanceConfig(enabled=False)
    state = _run(cfg, torch.full((2, 6), 5.0), 10)
    assert torch.equal(state.offset, torch.zeros(2, 6)) and torch.equal(state.velocity, torch.zeros(2, 6))


@pytest.mark.parametrize("dt", [1 / 500, 1 / 200, 1 / 100, 1 / 60, 1 / 20])
def test_default_gains_are_stable_over_the_supported_rates(dt: float) -> None:
    cfg = AdmittanceConfig()
    check_admittance_stability(cfg, dt)
    start = AdmittanceState(torch.full((1, 6), 0.01, dtype=F64), torch.zeros(1, 6, dtype=F64))
    state = _run(cfg, torch.zeros(1, 6, dtype=F64), round(5 / dt), dt, start)
    assert float(state.offset.abs().max()) < 1e-6


def test_unstable_step_is_refused_with_the_bound() -> None:
    cfg = AdmittanceConfig()
    with pytest.raises(ValueError, match=r"unstable at dt=0\.1 s.*largest stable dt is 0\.0828"):
        admittance_step(zero_admittance_state(1), torch.zeros(1, 6), cfg, 0.1)
    with pytest.raises(ValueError, match="dt must be > 0"):
        check_admittance_stability(cfg, 0.0)


def test_stability_condition_matches_the_eigenvalues_of_the_update() -> None:
    """The documented condition h^2 K/M + 2 h D/M < 4 is exactly 'spectral radius < 1' of the integrator."""
    rng = np.random.default_rng(4)
    for _ in range(2000):
        mass, damping, stiffness, h = (
            rng.uniform(0.01, 10),
            rng.uniform(0, 300),
            rng.uniform(0, 5000),
            rng.uniform(1e-3, 0.2),
        )
        a, c = h * h * stiffness / mass, h * damping / mass
        update = np.array([[1 - a, h * (1 - c)], [-h * stiffness / mass, 1 - c]])  # (x, v) -> (x', v')
        radius = np.abs(np.linalg.eigvals(update)).max()
        value = a + 2 * c
        if abs(value - 4) > 1e-3 and abs(radius - 1) > 1e-6:
            assert (value < 4) == (radius < 1), (mass, damping, stiffness, h)
        cfg = AdmittanceConfig(mass_translation=mass, damping_translation=damping, stiffness_translation=stiffness)
        bound = max_stable_dt(dataclasses.replace(cfg, mass_rotation=1e6))  # only the translational part binds
        assert (h < bound) == (value < 4) or abs(value - 4) < 1e-6


def test_integrator_matches_the_update_matrix() -> None:
    cfg = AdmittanceConfig()
    h, m, d, k = 1 / 50, cfg.mass_translation, cfg.damping_translation, cfg.stiffness_translation
    state = AdmittanceState(
        torch.tensor([[0.001, 0, 0, 0, 0, 0]], dtype=F64), torch.tensor([[0.02, 0, 0, 0, 0, 0]], dtype=F64)
    )
    new = admittance_step(state, torch.zeros(1, 6, dtype=F64), cfg, h)
    update = np.array([[1 - h * h * k / m, h * (1 - h * d / m)], [-h * k / m, 1 - h * d / m]])
    x, v = update @ np.array([0.001, 0.02])
    assert float(new.offset[0, 0]) == pytest.approx(x, abs=1e-15) and float(new.velocity[0, 0]) == pytest.approx(
        v, abs=1e-15
    )


def test_config_validation_names_the_field() -> None:
    with pytest.raises(ValueError, match="mass_translation must be > 0"):
        AdmittanceConfig(mass_translation=0.0)
    with pytest.raises(ValueError, match="stiffness_rotation must be >= 0"):
        AdmittanceConfig(stiffness_rotation=-1.0)
    with pytest.raises(ValueError, match=r"wrench must have shape \(B, 6\)"):
        admittance_step(zero_admittance_state(2), torch.zeros(2, 3), AdmittanceConfig(), 0.01)


def test_reset_and_float32_state() -> None:
    cfg = AdmittanceConfig()
    state = _run(cfg, torch.ones(4, 6), 20)
    assert state.offset.dtype == torch.float32
    reset = reset_admittance_state(state, torch.tensor([1, 3]))
    assert torch.equal(reset.offset[[1, 3]], torch.zeros(2, 6)) and torch.equal(
        reset.velocity[[1, 3]], torch.zeros(2, 6)
    )
    assert torch.equal(reset.offset[[0, 2]], state.offset[[0, 2]])
    mask = reset_admittance_state(state, torch.tensor([True, False, False, False]))
    assert torch.equal(mask.offset[0], torch.zeros(6)) and torch.equal(mask.offset[1:], state.offset[1:])
    assert float(state.offset[1].abs().min()) > 0  # the input state is not modified


def test_apply_offset_to_target_pose() -> None:
    target = torch.tensor([[0.4, 0.0, 0.3, 0.0, 1.0, 0.0, 0.0]], dtype=F64)  # gripper pointing down (180 deg about x)
    offset = torch.tensor([[0.01, -0.02, 0.005, 0.0, 0.0, math.pi / 2]], dtype=F64)
    moved = apply_admittance_offset(target, offset)
    torch.testing.assert_close(moved[:, :3], target[:, :3] + offset[:, :3])
    # The rotation offset turns the target about the *world* z axis: R' = Rz(90 deg) R.
    rz = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=F64)
    torch.testing.assert_close(quaternion_to_matrix(moved[:, 3:]), rz @ quaternion_to_matrix(target[:, 3:]))
    torch.testing.assert_close(apply_admittance_offset(target, torch.zeros(1, 6, dtype=F64)), target)


def test_offset_about_a_remote_centre_turns_the_target_about_that_point() -> None:
    """A rotation offset about the part's tip (a remote centre) leaves the tip where it was and swings the TCP;
    a translation offset moves the tip by exactly itself."""
    target = torch.tensor([[0.4, 0.0, 0.3, 0.0, 1.0, 0.0, 0.0]], dtype=F64)  # the TCP
    tip = torch.tensor([[0.4, 0.0, 0.24]], dtype=F64)  # 6 cm below it
    turn = torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.1, 0.0]], dtype=F64)  # 0.1 rad about the world y axis
    moved = apply_admittance_offset(target, turn, tip)
    tip_in_tcp = quaternion_apply(
        torch.tensor([[0.0, -1.0, 0.0, 0.0]], dtype=F64), tip - target[:, :3]
    )  # the tip in the TCP frame
    tip_after = moved[:, :3] + quaternion_apply(moved[:, 3:], tip_in_tcp)
    torch.testing.assert_close(tip_after, tip)
    lever = 0.06
    torch.testing.assert_close(
        moved[:, :3], tip + lever * torch.tensor([[math.sin(0.1), 0.0, math.cos(0.1)]], dtype=F64)
    )
    # the orientation is turned exactly as about the TCP; a pure translation moves every point by itself
    torch.testing.assert_close(moved[:, 3:], apply_admittance_offset(target, turn)[:, 3:])
    shift = torch.tensor([[0.01, -0.02, 0.005, 0.0, 0.0, 0.0]], dtype=F64)
    torch.testing.assert_close(apply_admittance_offset(target, shift, tip), apply_admittance_offset(target, shift))


def test_wrench_about_another_point_keeps_the_force_and_moves_the_torque() -> None:
    """A 2 N lateral push on the tip, 6 cm below the TCP: 0.12 N m about the TCP, none about the tip itself."""
    tcp = torch.tensor([[0.0, 0.0, 0.3]], dtype=F64)
    tip = torch.tensor([[0.0, 0.0, 0.24]], dtype=F64)
    force = torch.tensor([[2.0, 0.0, 0.0]], dtype=F64)
    about_tcp = torch.cat([force, torch.linalg.cross(tip - tcp, force, dim=1)], dim=1)
    torch.testing.assert_close(about_tcp[:, 3:], torch.tensor([[0.0, -0.12, 0.0]], dtype=F64))
    about_tip = wrench_about(about_tcp, tcp, tip)
    torch.testing.assert_close(about_tip, torch.cat([force, torch.zeros(1, 3, dtype=F64)], dim=1))
    torch.testing.assert_close(wrench_about(about_tip, tip, tcp), about_tcp)  # and back
