"""Quadrotor Newton-Euler dynamics with the aerodynamic terms of DESIGN.md §3.

This is the one dynamics function of the project: the simulator integrates
it, the nominal model is the same function with ``A_k = 0``, the controllers'
feed-forward and the tests use it. It is plain numpy, works on a single state
``(12,)`` or a batch ``(..., 12)``, and never imports rclpy.

State ``s = [x, y, z, phi, theta, psi, vx, vy, vz, p, q, r]``: position and
velocity in the world frame (ENU, z up, m and m/s), ZYX Euler angles (rad),
body rates (rad/s). Input ``u = [u1, u2, u3, u4]`` in the vehicle's input
quantity: for the paper's vehicle ``u_i = omega_i^2`` ((rad/s)^2) in the "+"
layout (1 at +x, 2 at -y, 3 at -x, 4 at +y); any other vehicle brings its own
(4, 4) mixer and, possibly, products of inertia (``QuadParams.mixer``, from
its vehicle file), with ``u_i`` the rotor thrust in N or omega^2.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from quad_common.kinematics import euler_rates_from_trig, rotation_rows_from_trig
from quad_common.params import QuadParams

__all__ = [
    "INPUT_NAMES",
    "N_INPUT",
    "N_STATE",
    "STATE_NAMES",
    "collective_thrust",
    "dynamics_equations",
    "hover_state",
    "mix",
    "mixer_matrix",
    "rk4_step",
    "rk4_step_floats",
    "rotation_matrix",
    "state_derivative",
    "unmix",
]

STATE_NAMES: tuple[str, ...] = ("x", "y", "z", "phi", "theta", "psi", "vx", "vy", "vz", "p", "q", "r")
INPUT_NAMES: tuple[str, ...] = ("u1", "u2", "u3", "u4")
N_STATE = 12
N_INPUT = 4

FloatArray = NDArray[np.float64]


def rotation_matrix(phi: ArrayLike, theta: ArrayLike, psi: ArrayLike) -> FloatArray:
    """Body-to-world rotation R = Rz(psi) Ry(theta) Rx(phi), eq. (3); shape (..., 3, 3)."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    rows = rotation_rows_from_trig(sf, cf, st, ct, sp, cp)
    if np.ndim(cf) == 0 and np.ndim(ct) == 0 and np.ndim(cp) == 0:
        # One attitude (odometry's, every message in the controller): the array at once, a fifth of the stacking time.
        return np.array(rows)
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def mixer_matrix(params: QuadParams) -> FloatArray:
    """M with [T, tau_phi, tau_theta, tau_psi] = M u (eqs. 1-2 for the paper's "+" layout; any vehicle's mixer)."""
    return params.mixer_array()


def collective_thrust(u: ArrayLike, params: QuadParams) -> float:
    """Total rotor thrust [N] of one input (4,): k * sum(u) for the paper's layout, the mixer's first row else."""
    arr = np.asarray(u, dtype=float)
    if params.mixer is None:
        return params.k * float(np.sum(arr))
    return float(np.dot(params.mixer[0], arr))


def mix(u: ArrayLike, params: QuadParams) -> FloatArray:
    """Rotor inputs (..., 4) -> [thrust N, tau_phi, tau_theta, tau_psi N m] (..., 4)."""
    return np.asarray(u, dtype=float) @ mixer_matrix(params).T


def unmix(wrench: ArrayLike, params: QuadParams) -> FloatArray:
    """[thrust, tau_phi, tau_theta, tau_psi] (..., 4) -> rotor inputs (..., 4), unsaturated."""
    return np.asarray(wrench, dtype=np.float64) @ np.linalg.inv(mixer_matrix(params)).T


def state_derivative(
    s: ArrayLike,
    u: ArrayLike,
    params: QuadParams,
    disturbance: ArrayLike | None = None,
) -> FloatArray:
    """s_dot = f(s, u) of DESIGN.md §3, aerodynamics included when ``params.A_k > 0``.

    Args:
        s: state (..., 12).
        u: rotor inputs u_i = omega_i^2 (..., 4); not clipped here (the plant clips).
        params: vehicle constants.
        disturbance: optional additive accelerations (..., 6): linear (world, m/s^2)
            then angular (body, rad/s^2), the paper's Gaussian d.

    Returns:
        s_dot with the broadcast leading shape of ``s`` and ``u``.
    """
    s = np.asarray(s, dtype=float)
    u = np.asarray(u, dtype=float)
    out = None
    if s.ndim == 1 and u.ndim == 1:
        # A single state: the same equations on Python floats with ``math``,
        # about ten times faster than numpy on 0-d arrays (the simulator's case).
        try:
            out = np.array(dynamics_equations(s.tolist(), u.tolist(), params, math.sin, math.cos, math.sqrt))
        except (ValueError, OverflowError):
            pass  # inf/nan in the state: numpy below returns nan/inf as an array would
    if out is None:
        comps = dynamics_equations(
            [s[..., i] for i in range(N_STATE)], [u[..., i] for i in range(N_INPUT)], params, np.sin, np.cos, np.sqrt
        )
        out = np.stack(np.broadcast_arrays(*comps), axis=-1)
    if disturbance is not None:
        out[..., 6:12] += np.asarray(disturbance, dtype=float)
    return out


def dynamics_equations(
    s: Sequence[Any],
    u: Sequence[Any],
    params: QuadParams,
    sin: Callable[[Any], Any],
    cos: Callable[[Any], Any],
    sqrt: Callable[[Any], Any],
) -> list[Any]:
    """The right-hand side, written once for floats (``math``), arrays (``numpy``) and symbols (CasADi).

    ``s`` and ``u`` are sequences of 12 and 4 scalars (floats, arrays or
    symbolic expressions); ``sin``, ``cos``, ``sqrt`` the matching functions.
    ``abs`` and arithmetic are Python's, so any type overloading them works.
    """
    _, _, _, phi, theta, psi, vx, vy, vz, p, q, r = s
    u1, u2, u3, u4 = u

    cf, sf = cos(phi), sin(phi)
    ct, st = cos(theta), sin(theta)
    cp, sp = cos(psi), sin(psi)
    tt = st / ct

    if params.mixer is None:
        thrust = params.k * (u1 + u2 + u3 + u4)
        tau_phi = params.l * params.k * (u4 - u2)
        tau_theta = params.l * params.k * (u3 - u1)
        tau_psi = params.b * (-u1 + u2 - u3 + u4)
    else:  # any layout: the vehicle's (4, 4) mixer, row by row
        thrust, tau_phi, tau_theta, tau_psi = (
            row[0] * u1 + row[1] * u2 + row[2] * u3 + row[3] * u4 for row in params.mixer
        )

    # Euler-angle rates, eta_dot = W(eta) omega (quad_common.kinematics).
    phi_dot, theta_dot, psi_dot = euler_rates_from_trig(sf, cf, tt, ct, p, q, r)

    # Translational: -g e3 + R e3 T / m + a_aero (world frame).
    t_m = thrust / params.m
    ax = (cp * st * cf + sp * sf) * t_m
    ay = (sp * st * cf - cp * sf) * t_m
    az = ct * cf * t_m - params.g

    # Rotational: I^-1 (tau - omega x I omega).
    ixx, iyy, izz = params.Ixx, params.Iyy, params.Izz
    if params.diagonal_inertia:
        p_dot = (tau_phi + (iyy - izz) * q * r) / ixx
        q_dot = (tau_theta + (izz - ixx) * p * r) / iyy
        r_dot = (tau_psi + (ixx - iyy) * p * q) / izz
    else:
        p_dot, q_dot, r_dot = _euler_equations(params, (tau_phi, tau_theta, tau_psi), (p, q, r))

    if params.A_k != 0.0:
        # Eqs. (30)-(31) as decided in DESIGN.md §3: drag opposes motion, the
        # angular term is a force at the arm l divided by the inertia.
        dx, dy, dz = vx + vx * abs(vx), vy + vy * abs(vy), vz + vz * abs(vz)
        horiz_sq = vx * vx + vy * vy
        c_lin = params.A_k / params.m
        ax = ax - c_lin * dx
        ay = ay - c_lin * dy
        az = az + c_lin * (-dz + sqrt(horiz_sq) + horiz_sq)
        c_ang = params.A_k * params.l
        p_dot = p_dot + c_ang * dy / ixx
        q_dot = q_dot + c_ang * dx / iyy
        r_dot = r_dot + c_ang * (vx + vy) / izz

    return [vx, vy, vz, phi_dot, theta_dot, psi_dot, ax, ay, az, p_dot, q_dot, r_dot]


def _euler_equations(params: QuadParams, tau: Sequence[Any], omega: Sequence[Any]) -> list[Any]:
    """I^-1 (tau - omega x I omega) for a full inertia, written with Python arithmetic (floats, arrays, symbols)."""
    inertia = params.inertia_matrix().tolist()
    inverse = np.linalg.inv(params.inertia_matrix()).tolist()
    p, q, r = omega
    ip, iq, ir = (row[0] * p + row[1] * q + row[2] * r for row in inertia)  # I omega
    rhs = (tau[0] - (q * ir - r * iq), tau[1] - (r * ip - p * ir), tau[2] - (p * iq - q * ip))
    return [row[0] * rhs[0] + row[1] * rhs[1] + row[2] * rhs[2] for row in inverse]


def rk4_step(
    s: ArrayLike,
    u: ArrayLike,
    dt: float,
    params: QuadParams,
    disturbance: ArrayLike | None = None,
) -> FloatArray:
    """One classical Runge-Kutta step of ``state_derivative`` with u held (zero-order hold)."""
    s = np.asarray(s, dtype=float)
    k1 = state_derivative(s, u, params, disturbance)
    k2 = state_derivative(s + 0.5 * dt * k1, u, params, disturbance)
    k3 = state_derivative(s + 0.5 * dt * k2, u, params, disturbance)
    k4 = state_derivative(s + dt * k3, u, params, disturbance)
    return s + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_step_floats(
    s: list[float], u: list[float], dt: float, params: QuadParams, disturbance: list[float] | None = None
) -> list[float]:
    """:func:`rk4_step` on Python floats: the same operations in the same order, so bit for bit its result.

    The simulator's 1 kHz inner loop: each of the four stages is one call of
    :func:`dynamics_equations` with ``math``, and no numpy array is made or
    converted (about 400 of them per 0.1 s tick otherwise). Raises
    ``ValueError`` or ``OverflowError`` on a non-finite state, where the
    caller falls back to :func:`rk4_step` (which returns NaN/inf as arrays do).
    """
    half, sixth = 0.5 * dt, dt / 6.0

    # No float() per element: the values are floats already (or numpy float64 from a caller's parameters,
    # whose arithmetic is the same IEEE double's); the conversion cost a tenth of the step.
    def f(x: list[float]) -> list[float]:
        k: list[float] = dynamics_equations(x, u, params, math.sin, math.cos, math.sqrt)
        if disturbance is not None:
            k[6:12] = [a + d for a, d in zip(k[6:12], disturbance)]
        return k

    k1 = f(s)
    k2 = f([a + half * b for a, b in zip(s, k1)])
    k3 = f([a + half * b for a, b in zip(s, k2)])
    k4 = f([a + dt * b for a, b in zip(s, k3)])
    return [a + sixth * (((b1 + 2.0 * b2) + 2.0 * b3) + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4)]


def hover_state(position: ArrayLike = (0.0, 0.0, 0.0), yaw: float = 0.0) -> FloatArray:
    """A state at rest, level, at ``position`` with heading ``yaw``."""
    s = np.zeros(N_STATE)
    s[0:3] = np.asarray(position, dtype=float)
    s[5] = yaw
    return s
