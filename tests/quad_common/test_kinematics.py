"""The one Euler kinematics (quad_common.kinematics) against exact values and central finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from numdiff import central_differences
from quad_common import (
    QuadParams,
    euler_rate_matrix,
    euler_rates,
    euler_rates_factored,
    euler_rates_from_trig,
    euler_rates_hessian,
    euler_rates_jacobian,
    euler_rates_of,
    state_derivative,
)


def _points(seed: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Attitudes well inside theta = ±pi/2, rates of a few rad/s."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, (n, 3)), rng.uniform(-3.0, 3.0, (n, 3))


def test_level_attitude_gives_the_identity():
    np.testing.assert_array_equal(euler_rate_matrix(0.0, 0.0), np.eye(3))
    omega = np.array([0.3, -1.2, 2.5])
    np.testing.assert_array_equal(euler_rates(np, np.zeros(3), omega), omega)


def test_zero_pitch_is_a_rotation_about_x():
    # theta = 0: W = [[1, 0, 0], [0, cos phi, -sin phi], [0, sin phi, cos phi]].
    phi = 0.7
    c, s = math.cos(phi), math.sin(phi)
    np.testing.assert_allclose(euler_rate_matrix(phi, 0.0), [[1, 0, 0], [0, c, -s], [0, s, c]], rtol=0, atol=1e-15)


def test_exact_values_at_a_pitched_attitude():
    # phi = 0, theta = pi/4: tan = 1, 1/cos = sqrt(2); eta_dot = (p + r, q, sqrt(2) r).
    w = euler_rate_matrix(0.0, math.pi / 4)
    np.testing.assert_allclose(w, [[1, 0, 1], [0, 1, 0], [0, 0, math.sqrt(2)]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(
        euler_rates_of(0.0, math.pi / 4, 1.0, 2.0, 3.0, math), (4.0, 2.0, 3.0 * math.sqrt(2)), rtol=0, atol=1e-14
    )


def test_every_form_is_the_same_function():
    eta, omega = _points(0, 20)
    w = euler_rate_matrix(eta[:, 0], eta[:, 1])
    batched = euler_rates(np, eta, omega)
    np.testing.assert_allclose(batched, np.einsum("nij,nj->ni", w, omega), rtol=0, atol=1e-13)
    for i in range(len(eta)):
        scalars = euler_rates_of(*eta[i, :2], *omega[i], math)
        np.testing.assert_allclose(scalars, batched[i], rtol=0, atol=1e-14)
    torch = pytest.importorskip("torch")
    got = euler_rates(torch, torch.tensor(eta), torch.tensor(omega)).numpy()
    np.testing.assert_allclose(got, batched, rtol=0, atol=1e-14)


def test_the_simulator_dynamics_use_these_kinematics():
    eta, omega = _points(1, 10)
    for e, o in zip(eta, omega):
        s = np.concatenate([[1.0, 2.0, 3.0], e, [0.5, -0.5, 0.2], o])
        sf, cf, st, ct = math.sin(e[0]), math.cos(e[0]), math.sin(e[1]), math.cos(e[1])
        want = euler_rates_from_trig(sf, cf, st / ct, ct, *o)
        assert tuple(state_derivative(s, np.full(4, 4.0), QuadParams())[3:6]) == want  # the very same operations


def test_jacobian_matches_central_differences():
    eta, omega = _points(2, 10)
    d_eta, d_omega = euler_rates_jacobian(eta, omega)
    assert d_eta.shape == d_omega.shape == (10, 3, 3)
    for i in range(len(eta)):
        fd_eta, fd_omega = central_differences(lambda e, o: euler_rates(np, e, o), eta[i], omega[i])
        np.testing.assert_allclose(d_eta[i], fd_eta, rtol=0, atol=1e-8)
        np.testing.assert_allclose(d_omega[i], fd_omega, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(d_eta[:, :, 2], 0.0)  # psi does not enter
    np.testing.assert_array_equal(d_omega, euler_rate_matrix(eta[:, 0], eta[:, 1]))
    single = euler_rates_jacobian(eta[0], omega[0])
    np.testing.assert_array_equal(single[0], d_eta[0])


def test_factored_form_is_the_same_function_and_jacobian():
    # The NMPC's second-order pass evaluates eta_dot and its Jacobian as [p + tan A, B, A sec]:
    # equal to the direct form to rounding, and its Jacobian to finite differences.
    eta, omega = _points(5, 10)
    value, d_eta, d_omega = euler_rates_factored(eta, omega)
    np.testing.assert_allclose(value, euler_rates(np, eta, omega), rtol=0, atol=1e-14)
    direct_eta, direct_omega = euler_rates_jacobian(eta, omega)
    np.testing.assert_allclose(d_eta, direct_eta, rtol=0, atol=1e-14)
    np.testing.assert_allclose(d_omega, direct_omega, rtol=0, atol=1e-14)
    for i in range(len(eta)):
        fd_eta, fd_omega = central_differences(lambda e, o: euler_rates_factored(e, o)[0], eta[i], omega[i])
        np.testing.assert_allclose(d_eta[i], fd_eta, rtol=0, atol=1e-8)
        np.testing.assert_allclose(d_omega[i], fd_omega, rtol=0, atol=1e-8)
    level = euler_rates_factored(np.zeros(3), np.array([0.3, -1.2, 2.5]))
    np.testing.assert_array_equal(level[0], [0.3, -1.2, 2.5])
    np.testing.assert_array_equal(level[2], np.eye(3))


def _gradient(a: np.ndarray) -> object:
    """(eta, omega) -> d(a^T eta_dot) / d(eta, omega), (6,)."""

    def grad(eta: np.ndarray, omega: np.ndarray) -> np.ndarray:
        d_eta, d_omega = euler_rates_jacobian(eta, omega)
        return np.concatenate([a @ d_eta, a @ d_omega])

    return grad


def test_hessian_matches_central_differences_of_the_jacobian():
    eta, omega = _points(3, 10)
    a = np.random.default_rng(4).normal(0, 1, (10, 3))
    hess = euler_rates_hessian(eta, omega, a)
    assert hess.shape == (10, 6, 6)
    for i in range(len(eta)):
        fd_eta, fd_omega = central_differences(_gradient(a[i]), eta[i], omega[i])
        np.testing.assert_allclose(hess[i], np.hstack([fd_eta, fd_omega]), rtol=0, atol=1e-7)
    np.testing.assert_array_equal(hess, hess.transpose(0, 2, 1))
    np.testing.assert_array_equal(hess[:, 3:, 3:], 0.0)  # linear in omega
    np.testing.assert_array_equal(hess[:, 2, :], 0.0)  # psi does not enter
    np.testing.assert_array_equal(hess[:, 3, :], 0.0)  # p enters phi_dot linearly, alone


def test_hessian_exact_values_at_level_attitude():
    # phi = theta = 0: A = r, B = q; the non-zero second derivatives of a^T eta_dot are
    # (phi, phi) = -a1 q - a2 r, (phi, theta) = a0 q, (theta, theta) = a2 r,
    # (phi, q) = a2, (phi, r) = -a1, (theta, r) = a0.
    a0, a1, a2, q, r = 0.5, -1.5, 2.0, 0.7, -0.3
    hess = euler_rates_hessian(np.zeros(3), np.array([0.4, q, r]), np.array([a0, a1, a2]))
    want = np.zeros((6, 6))
    for (i, j), v in {
        (0, 0): -a1 * q - a2 * r,
        (0, 1): a0 * q,
        (1, 1): a2 * r,
        (0, 4): a2,
        (0, 5): -a1,
        (1, 5): a0,
    }.items():
        want[i, j] = want[j, i] = v
    np.testing.assert_allclose(hess, want, rtol=0, atol=1e-15)


def test_the_rotation_is_the_simulator_s_in_numpy_and_torch_and_its_derivatives_are_exact():
    import torch

    from quad_common.dynamics import rotation_matrix
    from quad_common.kinematics import rotation, rotation_derivatives, skew

    eta, _ = _points(7, 6)
    r = rotation(np, eta)
    np.testing.assert_array_equal(r, rotation_matrix(eta[:, 0], eta[:, 1], eta[:, 2]))
    np.testing.assert_allclose(r @ r.transpose(0, 2, 1), np.broadcast_to(np.eye(3), (6, 3, 3)), atol=1e-15)
    np.testing.assert_allclose(rotation(torch, torch.tensor(eta)).numpy(), r, rtol=0, atol=1e-15)
    d_r = rotation_derivatives(r, eta[:, 0])
    h = 1e-6
    for j in range(3):
        step = np.zeros(3)
        step[j] = h
        fd = (rotation(np, eta + step) - rotation(np, eta - step)) / (2 * h)
        np.testing.assert_allclose(d_r[..., j], fd, rtol=0, atol=1e-9)
    w = np.array([0.3, -1.2, 2.0])
    np.testing.assert_array_equal(skew(w) @ np.array([1.0, 2.0, 3.0]), np.cross(w, [1.0, 2.0, 3.0]))
