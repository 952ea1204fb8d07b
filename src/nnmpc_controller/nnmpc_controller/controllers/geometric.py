"""Geometric tracking controller on SE(3) (Lee, Leok, McClamroch 2010) on the nominal model.

The classical baseline: it knows the Newton-Euler model without aerodynamics,
adds a bounded integral of the position error (so steady drag and lift are
trimmed away), limits the tilt, and maps [thrust, torques] to rotor inputs
through the inverse mixer with a saturation that gives up yaw authority first.

It runs at the loop's rate with the command held in between, so the attitude
loop is tuned well inside that bandwidth (natural frequency ``att_wn``
rad/s), and the position loop a factor slower. Desired body rates come from
the reference horizon: the attitude that its next point's acceleration needs,
differenced over one tick.

Any vehicle: the gains are shapes per unit mass and inertia (the force is
``m`` times an acceleration, the torque the full inertia times an angular
acceleration), the allocation is the vehicle's mixer and input range. The
bandwidths and the tilt limit were tuned for the paper's vehicle at 10 Hz;
:meth:`GeometricGains.for_vehicle` keeps exactly those for the paper and
derives them from the rate and the thrust range for any other vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from nnmpc_controller.controllers.base import ControlOutput
from quad_common import Horizon, QuadParams, rotation_matrix
from quad_common.errors import ConfigError
from quad_common.params import TICK_S
from quad_common.vehicle import DEFAULT_VEHICLE

__all__ = [
    "ATTITUDE_RAD_PER_TICK",
    "LOOP_SEPARATION",
    "THRUST_SHARE_FOR_TILT",
    "TILT_BOUNDS_RAD",
    "GeometricController",
    "GeometricGains",
    "tilt_limit",
]

ATTITUDE_RAD_PER_TICK = 0.2  # another vehicle's attitude loop: natural frequency times the tick
LOOP_SEPARATION = 6.0  # another vehicle's attitude loop over its position loop (natural frequencies)

E3 = np.array([0.0, 0.0, 1.0])
# Another vehicle's tilt limit: the tilt at which holding altitude, m g / cos(tilt), takes this share of its
# largest collective thrust (the rest is left for the roll and pitch torques), kept within TILT_BOUNDS_RAD.
THRUST_SHARE_FOR_TILT = 0.8
TILT_BOUNDS_RAD = (math.radians(10.0), math.radians(60.0))


def tilt_limit(params: QuadParams) -> float:
    """The tilt [rad] at which holding altitude takes THRUST_SHARE_FOR_TILT of full thrust, within TILT_BOUNDS_RAD."""
    t_max = params.thrust_range[1]
    cos_tilt = min(1.0, params.m * params.g / (THRUST_SHARE_FOR_TILT * t_max)) if t_max > 0 else 1.0
    low, high = TILT_BOUNDS_RAD
    return min(max(math.acos(cos_tilt), low), high)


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
    # When the rotors saturate: False keeps the collective and shrinks roll/pitch (the paper's baseline, as it
    # was tuned); True moves the collective to make room for roll/pitch first (every other vehicle: at full
    # throttle a thrust-first allocation leaves no moment at all, and the Hummingbird tumbled).
    attitude_priority: bool = False

    def __post_init__(self) -> None:
        for name in ("pos_wn", "pos_zeta", "att_wn", "att_zeta", "max_tilt_rad", "dt"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"geometric gain '{name}' = {value!r} must be finite and > 0")
        if self.max_tilt_rad >= math.pi / 2:
            raise ConfigError(f"geometric gain 'max_tilt_rad' = {self.max_tilt_rad} must be below pi/2")

    @classmethod
    def for_vehicle(cls, params: QuadParams, dt: float) -> GeometricGains:
        """The gains for ``params``'s vehicle at tick ``dt``: the paper's unchanged, any other's derived.

        The paper's vehicle (``params.vehicle == "paper"``) gets the defaults at any ``dt``, as before.
        Another vehicle's loops are set by its tick, not copied from the paper's 10 Hz: the attitude loop at
        :data:`ATTITUDE_RAD_PER_TICK` rad per tick (20 rad/s at 100 Hz, beside RotorPy's own SE3Control on the
        Hummingbird, sqrt(544) = 23 rad/s), the position loop :data:`LOOP_SEPARATION` times slower (cascaded loops
        need their time scales apart: with the paper's ratio of 2.9 and per-tick scaling, a 1 m start below the
        reference saturated the Hummingbird's thrust and tumbled it), the dampings unchanged, ``pos_ki`` the
        paper's pole pattern (``pos_ki / pos_wn^3`` as the paper's) and ``integral_limit`` so that the integral's
        authority stays the paper's ``pos_ki * integral_limit`` = 0.8 m/s^2. Its tilt limit comes from its
        thrust: ``acos(m g / (THRUST_SHARE_FOR_TILT * T_max))`` within :data:`TILT_BOUNDS_RAD` (the paper's
        30 degrees is not this rule's: it stays as tuned).
        """
        if params.vehicle == DEFAULT_VEHICLE:
            return cls(dt=dt)
        paper = cls()
        att_wn = ATTITUDE_RAD_PER_TICK / dt
        pos_wn = att_wn / LOOP_SEPARATION
        pos_ki = paper.pos_ki * (pos_wn / paper.pos_wn) ** 3
        return cls(
            pos_wn=pos_wn,
            pos_zeta=paper.pos_zeta,
            pos_ki=pos_ki,
            integral_limit=paper.pos_ki * paper.integral_limit / pos_ki,
            att_wn=att_wn,
            att_zeta=paper.att_zeta,
            attitude_priority=True,
            max_tilt_rad=tilt_limit(params),
            dt=dt,
        )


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
        self.gains = gains or GeometricGains.for_vehicle(params, TICK_S)
        g = self.gains
        self._kp = g.pos_wn**2
        self._kv = 2.0 * g.pos_zeta * g.pos_wn
        # Full inertia (diagonal for the paper: each row's off-diagonal products add exact zeros).
        self._inertia = params.inertia_matrix()
        self._kr = self._inertia * g.att_wn**2
        self._kw = self._inertia * 2.0 * g.att_zeta * g.att_wn
        self._mixer_inv = np.linalg.inv(params.mixer_array())
        self._thrust_min, self._thrust_max = params.thrust_range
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
        torque = -(self._kr @ e_r) - self._kw @ e_w + np.cross(omega, self._inertia @ omega)
        u, yaw_scale = self._allocate(thrust, torque)
        info = {
            "thrust_n": thrust,
            "attitude_error_rad": float(np.linalg.norm(e_r)),
            "position_error_m": float(np.linalg.norm(e_p)),
            "yaw_authority": yaw_scale,
        }
        return ControlOutput(u=u, info=info)

    def _allocate(self, thrust: float, torque: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
        """Inverse mixer with saturation: shed yaw torque first (never all of it: the aerodynamic yaw moment would
        spin the vehicle up), then (``attitude_priority``) move the collective to make room for roll/pitch, then
        shrink roll/pitch about the collective."""
        p = self.params
        thrust = min(max(thrust, self._thrust_min), self._thrust_max)
        yaw_scale = 1.0
        for yaw_scale in (1.0, 0.5, 0.25):
            u = self._mixer_inv @ np.array([thrust, torque[0], torque[1], yaw_scale * torque[2]])
            if np.all(u >= p.u_min) and np.all(u <= p.u_max):
                return u, yaw_scale
        # Attitude before collective: the collective closest to the wanted one at which the moments fit
        # (at full throttle there is no room left for any moment, and a vehicle that cannot turn is lost).
        per_newton = self._mixer_inv[:, 0]  # inputs per newton of collective, > 0 for every rotor
        delta = u - thrust * per_newton
        if not self.gains.attitude_priority:
            base = self._mixer_inv @ np.array([thrust, 0.0, 0.0, 0.0])
            return self._shrink(base, u - base), yaw_scale
        fits_from = float(np.max((p.u_min - delta) / per_newton))  # collectives at which every rotor is in range
        fits_to = float(np.min((p.u_max - delta) / per_newton))
        low, high = max(self._thrust_min, fits_from), min(self._thrust_max, fits_to)
        if low <= high:
            return min(max(thrust, low), high) * per_newton + delta, yaw_scale
        # No collective fits them: shrink the moments about the collective with the most room.
        middle = min(max(0.5 * (fits_from + fits_to), self._thrust_min), self._thrust_max)
        return self._shrink(np.asarray(middle * per_newton, dtype=np.float64), delta), yaw_scale

    def _shrink(self, base: NDArray[np.float64], delta: NDArray[np.float64]) -> NDArray[np.float64]:
        """``base + scale * delta`` with the largest scale in [0, 1] that keeps every rotor within its limits."""
        p = self.params
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(delta > 0, (p.u_max - base) / delta, np.where(delta < 0, (p.u_min - base) / delta, np.inf))
        scale = float(np.clip(np.min(room), 0.0, 1.0))
        return np.clip(base + scale * delta, p.u_min, p.u_max)
