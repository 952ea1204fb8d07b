"""Geometric tracking controller on SE(3) (Lee, Leok, McClamroch 2010) on the nominal model.

The classical baseline: it knows the Newton-Euler model without aerodynamics,
adds a bounded integral of the position error (so steady drag and lift are
trimmed away), limits the tilt, and maps [thrust, torques] to rotor inputs
through the inverse mixer with a saturation that gives up yaw authority first.

It runs at the loop's 10 Hz with the command held in between, so the attitude
loop is tuned well inside that bandwidth (natural frequency ``att_wn``
rad/s), and the position loop a factor slower. Desired body rates come from
the reference horizon: the attitude that its next point's acceleration needs,
differenced over one tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from nnmpc_controller.controllers.base import ControlOutput
from quad_common import Horizon, QuadParams, mixer_matrix, rotation_matrix
from quad_common.errors import ConfigError
from quad_common.params import TICK_S

__all__ = ["GeometricController", "GeometricGains"]

E3 = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class GeometricGains:
    """Loop shapes as natural frequency (rad/s) and damping ratio; limits in SI units."""

    pos_wn: float = 1.4
    pos_zeta: float = 0.9
    pos_ki: float = 0.4  # 1/s^3, integral gain per unit mass
    integral_limit: float = 2.0  # m s, bound on each integrated error component
    att_wn: float = 4.0
    att_zeta: float = 0.85
    max_tilt_rad: float = math.radians(30.0)
    dt: float = TICK_S

    def __post_init__(self) -> None:
        for name in ("pos_wn", "pos_zeta", "att_wn", "att_zeta", "max_tilt_rad", "dt"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"geometric gain '{name}' = {value!r} must be finite and > 0")
        if self.max_tilt_rad >= math.pi / 2:
            raise ConfigError(f"geometric gain 'max_tilt_rad' = {self.max_tilt_rad} must be below pi/2")


def _vee(m: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array([m[2, 1], m[0, 2], m[1, 0]])


def _desired_rotation(b3: NDArray[np.float64], yaw: float) -> NDArray[np.float64]:
    b1c = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    b2 = np.cross(b3, b1c)
    b2 /= np.linalg.norm(b2)
    return np.column_stack([np.cross(b2, b3), b2, b3])


class GeometricController:
    """Lee et al. SE(3) tracking with integral action, on the nominal (aero-free) model."""

    name = "geometric"

    def __init__(self, params: QuadParams, gains: GeometricGains | None = None) -> None:
        self.params = params
        self.gains = gains or GeometricGains()
        g = self.gains
        self._kp = g.pos_wn**2
        self._kv = 2.0 * g.pos_zeta * g.pos_wn
        self._inertia = np.array([params.Ixx, params.Iyy, params.Izz])
        self._kr = self._inertia * g.att_wn**2
        self._kw = self._inertia * 2.0 * g.att_zeta * g.att_wn
        self._mixer_inv = np.linalg.inv(mixer_matrix(params))
        self.reset()

    def reset(self) -> None:
        self._integral = np.zeros(3)

    def _force(self, accel_ref: NDArray[np.float64], feedback: NDArray[np.float64]) -> NDArray[np.float64]:
        """Desired force (world, N) with the tilt limited to ``max_tilt_rad``."""
        p = self.params
        force = p.m * (accel_ref + feedback + p.g * E3)
        force[2] = max(force[2], 0.1 * p.m * p.g)
        horizontal = math.hypot(force[0], force[1])
        max_horizontal = force[2] * math.tan(self.gains.max_tilt_rad)
        if horizontal > max_horizontal:
            force[:2] *= max_horizontal / horizontal
        return force

    def compute(self, state: NDArray[np.float64], reference: Horizon) -> ControlOutput:
        g = self.gains
        pos, eta, vel, omega = state[0:3], state[3:6], state[6:9], state[9:12]
        e_p = pos - reference.position[0]
        e_v = vel - reference.velocity[0]
        self._integral = np.clip(self._integral + e_p * g.dt, -g.integral_limit, g.integral_limit)
        feedback = -self._kp * e_p - self._kv * e_v - g.pos_ki * self._integral

        force = self._force(reference.acceleration[0], feedback)
        rot = rotation_matrix(*eta)
        thrust = float(force @ rot[:, 2])
        rot_d = _desired_rotation(force / np.linalg.norm(force), float(reference.yaw[0]))

        # Feed-forward body rate: the attitude the next reference point asks for, one tick on.
        omega_d = np.zeros(3)
        if len(reference) > 1:
            nxt = self._force(reference.acceleration[1], feedback)
            rot_next = _desired_rotation(nxt / np.linalg.norm(nxt), float(reference.yaw[1]))
            step = reference.dt if reference.dt > 0 else g.dt
            omega_d = _vee(rot_d.T @ rot_next - rot_next.T @ rot_d) / (2.0 * step)

        e_r = 0.5 * _vee(rot_d.T @ rot - rot.T @ rot_d)
        e_w = omega - rot.T @ rot_d @ omega_d
        torque = -self._kr * e_r - self._kw * e_w + np.cross(omega, self._inertia * omega)
        u, yaw_scale = self._allocate(thrust, torque)
        info = {
            "thrust_n": thrust,
            "attitude_error_rad": float(np.linalg.norm(e_r)),
            "position_error_m": float(np.linalg.norm(e_p)),
            "yaw_authority": yaw_scale,
        }
        return ControlOutput(u=u, info=info)

    def _allocate(self, thrust: float, torque: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
        """Inverse mixer with saturation: keep thrust, then roll/pitch, shed yaw torque first (never all of it: the aerodynamic yaw moment would spin the vehicle up)."""
        p = self.params
        thrust = min(max(thrust, 4 * p.k * p.u_min), 4 * p.k * p.u_max)
        yaw_scale = 1.0
        for yaw_scale in (1.0, 0.5, 0.25):
            u = self._mixer_inv @ np.array([thrust, torque[0], torque[1], yaw_scale * torque[2]])
            if np.all(u >= p.u_min) and np.all(u <= p.u_max):
                return u, yaw_scale
        # Still saturated: shrink the roll/pitch torques about the collective until they fit.
        base = self._mixer_inv @ np.array([thrust, 0.0, 0.0, 0.0])
        delta = u - base
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(delta > 0, (p.u_max - base) / delta, np.where(delta < 0, (p.u_min - base) / delta, np.inf))
        scale = float(np.clip(np.min(room), 0.0, 1.0))
        return np.clip(base + scale * delta, p.u_min, p.u_max), yaw_scale
