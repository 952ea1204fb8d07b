"""The one dynamics function against exact answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quad_common import (
    QuadParams,
    euler_rate_matrix,
    hover_state,
    mix,
    mixer_matrix,
    rk4_step,
    rotation_matrix,
    state_derivative,
    unmix,
)
from quad_common.params import InvalidParameterError
from quad_sim import Simulator

P = QuadParams()


def test_hover_input_is_table1_value():
    assert P.hover_input == pytest.approx(4.905, abs=1e-12)


@pytest.mark.parametrize("aero", [True, False])
def test_hover_is_an_exact_equilibrium(aero):
    params = P if aero else P.aero_off
    s = hover_state((1.0, -2.0, 3.0), yaw=0.7)
    u = np.full(4, params.hover_input)
    assert np.abs(state_derivative(s, u, params)).max() < 1e-12
    sim = Simulator(params, state=s)
    for _ in range(100):  # 10 s
        sim.step(u, 0.1)
    np.testing.assert_allclose(sim.state, s, atol=1e-9)


def test_free_fall_with_aero_is_slower_than_vacuum():
    sim_air, sim_vac = Simulator(P, state=hover_state((0, 0, 50))), Simulator(P.aero_off, state=hover_state((0, 0, 50)))
    for _ in range(20):
        sim_air.step(np.zeros(4), 0.1)
        sim_vac.step(np.zeros(4), 0.1)
    assert sim_vac.state[8] < sim_air.state[8] < 0.0  # drag opposes the motion


def test_pure_yaw_torque_gives_quadratic_yaw():
    delta = 0.3
    h = P.hover_input
    u = np.array([h - delta, h + delta, h - delta, h + delta])
    sim = Simulator(P, state=hover_state((0, 0, 3)))
    yaw_accel = 4 * P.b * delta / P.Izz
    for k in range(1, 21):
        sim.step(u, 0.1)
        t = 0.1 * k
        assert sim.state[5] == pytest.approx(0.5 * yaw_accel * t * t, rel=1e-9)
        assert sim.state[11] == pytest.approx(yaw_accel * t, rel=1e-9)
        np.testing.assert_allclose(
            sim.state[[0, 1, 2, 3, 4, 6, 7, 8, 9, 10]], [0, 0, 3, 0, 0, 0, 0, 0, 0, 0], atol=1e-12
        )


def test_rk4_converges_at_fourth_order():
    # On the smooth (aero-free) model: v|v| is only C1 at v = 0, which costs RK4 its order.
    s0 = hover_state((0, 0, 10)) + np.r_[np.zeros(3), 0.1, -0.2, 0.3, 2.0, 1.5, 1.0, 0.3, -0.2, 0.1]
    u = np.array([4.0, 6.0, 4.5, 5.5])

    def integrate(h: float, t_end: float = 1.0) -> np.ndarray:
        s = s0.copy()
        for _ in range(round(t_end / h)):
            s = rk4_step(s, u, h, P.aero_off)
        return s

    reference = integrate(0.05 / 64)
    errors = [np.abs(integrate(h) - reference).max() for h in (0.05, 0.025, 0.0125)]
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    assert all(3.7 < o < 4.4 for o in orders), orders


def test_mixer_matches_equations_and_round_trips():
    u = np.array([1.0, 2.0, 3.0, 4.5])
    thrust, tau_phi, tau_theta, tau_psi = mix(u, P)
    assert thrust == pytest.approx(P.k * u.sum())
    assert tau_phi == pytest.approx(P.l * P.k * (u[3] - u[1]))
    assert tau_theta == pytest.approx(P.l * P.k * (u[2] - u[0]))
    assert tau_psi == pytest.approx(P.b * (-u[0] + u[1] - u[2] + u[3]))
    rng = np.random.default_rng(0)
    batch = rng.uniform(0, 9, (50, 4))
    np.testing.assert_allclose(unmix(mix(batch, P), P), batch, atol=1e-12)
    assert np.linalg.matrix_rank(mixer_matrix(P)) == 4


def test_rotation_matrix_is_eq3_and_orthonormal():
    rng = np.random.default_rng(1)
    for phi, theta, psi in rng.uniform(-1.2, 1.2, (20, 3)):
        r = rotation_matrix(phi, theta, psi)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        cf, sf, ct, st, cp, sp = (
            math.cos(phi),
            math.sin(phi),
            math.cos(theta),
            math.sin(theta),
            math.cos(psi),
            math.sin(psi),
        )
        np.testing.assert_allclose(r[:, 2], [cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf], atol=1e-12)


def test_rotation_matrix_of_one_attitude_is_bit_for_bit_the_batched_one():
    rng = np.random.default_rng(2)
    angles = rng.uniform(-3.0, 3.0, (50, 3))
    batched = rotation_matrix(angles[:, 0], angles[:, 1], angles[:, 2])
    for (phi, theta, psi), expected in zip(angles, batched, strict=True):
        for args in ((phi, theta, psi), (float(phi), float(theta), float(psi))):  # numpy and Python floats
            one = rotation_matrix(*args)
            assert one.shape == (3, 3) and one.dtype == np.float64
            np.testing.assert_array_equal(one, expected)


def test_euler_rates_match_body_rates_by_finite_difference():
    """R(eta + W omega dt) = R(eta) (I + [omega]x dt) + O(dt^2): W is the right kinematics."""
    rng = np.random.default_rng(2)
    dt = 1e-6
    for eta, omega in zip(rng.uniform(-1, 1, (10, 3)), rng.normal(0, 1, (10, 3))):
        w = euler_rate_matrix(eta[0], eta[1])
        r_dot_fd = (rotation_matrix(*(eta + w @ omega * dt)) - rotation_matrix(*(eta - w @ omega * dt))) / (2 * dt)
        skew = np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]])
        np.testing.assert_allclose(r_dot_fd, rotation_matrix(*eta) @ skew, atol=1e-6)


def test_aero_terms_match_design_formula():
    s = np.zeros(12)
    s[2] = 5.0
    s[6:9] = [1.5, -2.0, 0.5]
    u = np.full(4, P.hover_input)
    diff = state_derivative(s, u, P) - state_derivative(s, u, P.aero_off)
    vx, vy, vz = s[6:9]
    lin = (P.A_k / P.m) * np.array(
        [-(vx + vx * abs(vx)), -(vy + vy * abs(vy)), -(vz + vz * abs(vz)) + math.hypot(vx, vy) + vx * vx + vy * vy]
    )
    ang = P.A_k * P.l * np.array([(vy + vy * abs(vy)) / P.Ixx, (vx + vx * abs(vx)) / P.Iyy, (vx + vy) / P.Izz])
    np.testing.assert_allclose(diff[6:9], lin, atol=1e-12)
    np.testing.assert_allclose(diff[9:12], ang, atol=1e-12)
    np.testing.assert_allclose(diff[:6], 0.0, atol=1e-15)


def test_batch_and_single_evaluation_agree():
    rng = np.random.default_rng(4)
    s = rng.normal(0, 1, (7, 12))
    u = rng.uniform(0, 9, (7, 4))
    batch = state_derivative(s, u, P)
    for i in range(7):
        np.testing.assert_allclose(batch[i], state_derivative(s[i], u[i], P), atol=1e-12)


def test_disturbance_adds_to_accelerations_only():
    d = np.array([0.1, -0.2, 0.3, 0.01, 0.02, -0.03])
    s, u = hover_state((0, 0, 3)), np.full(4, P.hover_input)
    np.testing.assert_allclose(
        state_derivative(s, u, P, d) - state_derivative(s, u, P), np.r_[np.zeros(6), d], atol=1e-15
    )


@pytest.mark.parametrize(
    "field, value, named",
    [
        ("m", -1.0, "m"),
        ("m", float("nan"), "m"),
        ("Ixx", 0.0, "Ixx"),
        ("u_max", -1.0, "u_max"),
        ("k", float("inf"), "k"),
        ("m", 10.0, "m"),
        ("u_max", 4.0, "m"),
    ],  # the last two: hover out of reach
)
def test_invalid_parameters_name_the_parameter(field, value, named):
    with pytest.raises(InvalidParameterError) as info:
        QuadParams(**{field: value})
    assert info.value.name == named and f"'{named}'" in str(info.value)


def test_rotor_layout_is_plus_with_rotor_4_on_plus_y():
    """More lift on rotor 4 (+y) than 2 (-y) rolls the vehicle right (+phi, FLU), so it accelerates to -y."""
    h = P.hover_input
    sim = Simulator(P.aero_off, state=hover_state((0, 0, 5)))
    sim.step([h, h - 0.05, h, h + 0.05], 0.5)
    assert sim.state[3] > 0 and sim.state[7] < 0 and abs(sim.state[4]) < 1e-12
    sim = Simulator(P.aero_off, state=hover_state((0, 0, 5)))
    sim.step([h - 0.05, h, h + 0.05, h], 0.5)  # rotor 3 (-x) over rotor 1 (+x): pitch up (+theta), accelerate to +x
    assert sim.state[4] > 0 and sim.state[6] > 0 and abs(sim.state[3]) < 1e-12
