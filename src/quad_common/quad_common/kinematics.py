"""Euler-angle kinematics eta_dot = W(eta) omega, with its first and second derivatives, written once.

ZYX Euler angles eta = (phi, theta, psi) (rad) and body rates
omega = (p, q, r) (rad/s) of DESIGN.md §3::

    W(eta) = [[1, sin(phi) tan(theta), cos(phi) tan(theta)],
              [0, cos(phi),            -sin(phi)          ],
              [0, sin(phi) / cos(theta), cos(phi) / cos(theta)]]

singular at theta = ±pi/2. The simulator's dynamics (``dynamics_equations``
on floats, arrays and CasADi symbols), the neural ODE's known kinematics
(numpy and torch) and the nonlinear MPC's exact Hessians all read the
expressions here, so there is one set of formulas to check
(tests/quad_common/test_kinematics.py against finite differences).

Two layers:

- :func:`euler_rates_from_trig` is the arithmetic alone, on the already
  computed sines and cosines: any type with Python's operators (floats,
  numpy, torch, CasADi). The simulator passes ``tan(theta)`` as
  ``sin/cos`` it already has, the network models ``tan`` itself.
- :func:`euler_rates` (arrays ``(..., 3)`` of numpy or torch, ``xp`` the
  array module) and :func:`euler_rates_of` (scalars, ``xp`` anything with
  ``sin``, ``cos``, ``tan``: ``math``, ``numpy``, ``casadi``).

The derivatives (numpy, batched ``(..., 3)``): :func:`euler_rate_matrix`
(d eta_dot / d omega), :func:`euler_rates_jacobian` (both blocks) and
:func:`euler_rates_hessian` (the Hessian of a^T eta_dot in (eta, omega)).

The second-order pass of the nonlinear MPC evaluates eta_dot and its
Jacobian in the factored form the Hessian is written in,
A = s_phi q + c_phi r, B = c_phi q - s_phi r, eta_dot = [p + tan(theta) A,
B, A / cos(theta)] (:func:`euler_rates_factored`): the same function,
rounded differently in the last bit. It is kept as it was so the NMPC's
commands stay bitwise those before the kinematics were gathered here (its
IPOPT solves amplify a last-bit change to ~1e-6 through a flipped
termination test); the tests hold both forms to each other and to finite
differences. No rclpy here.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "euler_rate_matrix",
    "euler_rates",
    "euler_rates_factored",
    "euler_rates_from_trig",
    "euler_rates_hessian",
    "euler_rates_jacobian",
    "euler_rates_of",
    "rotation",
    "rotation_derivatives",
    "rotation_rows_from_trig",
    "skew",
]

FloatArray = NDArray[np.float64]


def rotation_rows_from_trig(sf: Any, cf: Any, st: Any, ct: Any, sp: Any, cp: Any) -> tuple[tuple[Any, Any, Any], ...]:
    """The rows of the body-to-world rotation R = Rz(psi) Ry(theta) Rx(phi) (eq. 3) from the sines and cosines
    of phi, theta, psi: arithmetic only, for any type with Python's operators."""
    return (
        (cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf),
        (sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf),
        (-st, ct * sf, ct * cf),
    )


def rotation(xp: Any, eta: Any) -> Any:
    """R(eta) (..., 3, 3) of attitudes eta (..., 3), numpy or torch arrays (``xp`` the array module)."""
    phi, theta, psi = eta[..., 0], eta[..., 1], eta[..., 2]
    rows = rotation_rows_from_trig(xp.sin(phi), xp.cos(phi), xp.sin(theta), xp.cos(theta), xp.sin(psi), xp.cos(psi))
    return xp.stack([xp.stack(row, -1) for row in rows], -2)


def rotation_derivatives(r: FloatArray, phi: FloatArray) -> FloatArray:
    """dR/dphi, dR/dtheta, dR/dpsi (..., 3, 3, 3), the last axis the angle, of R = Rz(psi) Ry(theta) Rx(phi) given
    R (..., 3, 3) and phi (...,): R [e1]x, R [Rx(phi)^T e2]x and [e3]x R."""
    r = np.asarray(r, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    axis_theta = np.stack([np.zeros_like(phi), np.cos(phi), -np.sin(phi)], -1)  # Rx(phi)^T e2
    out = np.empty((*r.shape, 3))
    out[..., 0] = r @ _SKEW_E1
    out[..., 1] = r @ skew(axis_theta)
    out[..., 2] = _SKEW_E3 @ r
    return out


def skew(w: FloatArray) -> FloatArray:
    """[w]x (..., 3, 3), the matrix with [w]x v = w x v, of vectors w (..., 3)."""
    w = np.asarray(w, dtype=np.float64)
    z = np.zeros(w.shape[:-1])
    x, y, c = w[..., 0], w[..., 1], w[..., 2]
    return np.stack([np.stack([z, -c, y], -1), np.stack([c, z, -x], -1), np.stack([-y, x, z], -1)], -2)


_SKEW_E1 = skew(np.array([1.0, 0.0, 0.0]))  # [e1]x and [e3]x: rotation_derivatives' constant factors
_SKEW_E3 = skew(np.array([0.0, 0.0, 1.0]))


def euler_rates_from_trig(sf: Any, cf: Any, tt: Any, ct: Any, p: Any, q: Any, r: Any) -> tuple[Any, Any, Any]:
    """(phi_dot, theta_dot, psi_dot) from sin/cos of phi, tan/cos of theta and the body rates: arithmetic only."""
    return p + sf * tt * q + cf * tt * r, cf * q - sf * r, (sf * q + cf * r) / ct


def euler_rates_of(phi: Any, theta: Any, p: Any, q: Any, r: Any, xp: Any) -> tuple[Any, Any, Any]:
    """(phi_dot, theta_dot, psi_dot) for scalars or same-shape arrays; ``xp`` gives ``sin``, ``cos``, ``tan`` (math, numpy, casadi)."""
    return euler_rates_from_trig(xp.sin(phi), xp.cos(phi), xp.tan(theta), xp.cos(theta), p, q, r)


def euler_rates(xp: Any, eta: Any, omega: Any) -> Any:
    """eta_dot = W(eta) omega for numpy or torch arrays (..., 3); ``xp`` is the array module (``stack`` on the last axis)."""
    rates = euler_rates_of(eta[..., 0], eta[..., 1], omega[..., 0], omega[..., 1], omega[..., 2], xp)
    return xp.stack(list(rates), -1)


def euler_rate_matrix(phi: ArrayLike, theta: ArrayLike) -> FloatArray:
    """W(eta) with eta_dot = W(eta) omega_body, i.e. d eta_dot / d omega; shape (..., 3, 3). Singular at theta = ±pi/2."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, tt = np.cos(theta), np.tan(theta)
    one, zero = np.ones_like(cf), np.zeros_like(cf)
    return np.stack(
        [
            np.stack([one, sf * tt, cf * tt], axis=-1),
            np.stack([zero, cf, -sf], axis=-1),
            np.stack([zero, sf / ct, cf / ct], axis=-1),
        ],
        axis=-2,
    )


def euler_rates_jacobian(eta: FloatArray, omega: FloatArray) -> tuple[FloatArray, FloatArray]:
    """d eta_dot / d eta and d eta_dot / d omega = W(eta), each (..., 3, 3), for eta, omega (..., 3).

    eta_dot does not depend on psi, so the last column of the first block is 0.
    """
    phi, theta = eta[..., 0], eta[..., 1]
    q, r = omega[..., 1], omega[..., 2]
    sf, cf, ct, st, tt = np.sin(phi), np.cos(phi), np.cos(theta), np.sin(theta), np.tan(theta)
    sec2 = 1.0 / ct**2
    d_eta = np.zeros((*np.shape(phi), 3, 3))
    d_eta[..., 0, 0] = tt * (cf * q - sf * r)
    d_eta[..., 0, 1] = sec2 * (sf * q + cf * r)
    d_eta[..., 1, 0] = -sf * q - cf * r
    d_eta[..., 2, 0] = (cf * q - sf * r) / ct
    d_eta[..., 2, 1] = (sf * q + cf * r) * st / ct**2
    return d_eta, euler_rate_matrix(phi, theta)


def euler_rates_factored(eta: FloatArray, omega: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """eta_dot, d eta_dot / d eta and d eta_dot / d omega ((..., 3), (..., 3, 3), (..., 3, 3)) in the factored form.

    With A = s_phi q + c_phi r and B = c_phi q - s_phi r: eta_dot =
    [p + tan(theta) A, B, A sec(theta)], the form :func:`euler_rates_hessian`
    is written in (see the module's docstring for why it is kept).
    """
    phi, theta, p, q, r = eta[..., 0], eta[..., 1], omega[..., 0], omega[..., 1], omega[..., 2]
    sf, cf, tt, sec = np.sin(phi), np.cos(phi), np.tan(theta), 1.0 / np.cos(theta)
    sec2 = sec * sec
    a_, b_ = sf * q + cf * r, cf * q - sf * r
    value = np.stack([p + tt * a_, b_, a_ * sec], -1)
    d_eta = np.zeros((*np.shape(phi), 3, 3))
    d_omega = np.zeros((*np.shape(phi), 3, 3))
    d_eta[..., 0, 0], d_eta[..., 0, 1] = tt * b_, sec2 * a_
    d_omega[..., 0, 0], d_omega[..., 0, 1], d_omega[..., 0, 2] = 1.0, tt * sf, tt * cf
    d_eta[..., 1, 0] = -a_
    d_omega[..., 1, 1], d_omega[..., 1, 2] = cf, -sf
    d_eta[..., 2, 0], d_eta[..., 2, 1] = b_ * sec, a_ * sec * tt
    d_omega[..., 2, 1], d_omega[..., 2, 2] = sf * sec, cf * sec
    return value, d_eta, d_omega


def euler_rates_hessian(eta: FloatArray, omega: FloatArray, a: FloatArray) -> FloatArray:
    """d2(a^T eta_dot) / d(eta, omega)^2, (..., 6, 6), for eta, omega and weights a (..., 3).

    Variables in the order (phi, theta, psi, p, q, r). With A = s_phi q + c_phi r
    and B = c_phi q - s_phi r (so dA/dphi = B, dB/dphi = -A):
    eta_dot = [p + tan(theta) A, B, A / cos(theta)]; it is linear in omega and
    independent of psi, so only the (phi, theta) block and its coupling to
    (q, r) are non-zero.
    """
    phi, theta, q, r = eta[..., 0], eta[..., 1], omega[..., 1], omega[..., 2]
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    sf, cf, tt, sec = np.sin(phi), np.cos(phi), np.tan(theta), 1.0 / np.cos(theta)
    sec2 = sec * sec
    a_, b_ = sf * q + cf * r, cf * q - sf * r
    entries = {
        (0, 0): -a0 * tt * a_ - a1 * b_ - a2 * a_ * sec,
        (0, 1): a0 * sec2 * b_ + a2 * b_ * sec * tt,
        (1, 1): 2.0 * a0 * sec2 * tt * a_ + a2 * a_ * sec * (tt * tt + sec2),
        (0, 4): a0 * tt * cf - a1 * sf + a2 * cf * sec,
        (0, 5): -a0 * tt * sf - a1 * cf - a2 * sf * sec,
        (1, 4): a0 * sec2 * sf + a2 * sf * sec * tt,
        (1, 5): a0 * sec2 * cf + a2 * cf * sec * tt,
    }
    hess = np.zeros((*np.shape(phi), 6, 6))
    for (i, j), v in entries.items():
        hess[..., i, j] = v
        hess[..., j, i] = v
    return hess
