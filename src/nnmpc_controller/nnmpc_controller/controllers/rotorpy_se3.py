"""``rotorpy-se3``: RotorPy's own ``SE3Control``, a controller no one here wrote, behind our Controller protocol.

Why: every other baseline of the project was written here, on our dynamics. RotorPy 3.0.0's
``rotorpy.controllers.quadrotor_control.SE3Control`` (Lee et al. geometric tracking, RotorPy's gains) is
imported and called as it is; this module only translates (no RotorPy code is copied):

- **Vehicle.** ``SE3Control(quad_params)`` gets :meth:`quad_common.vehicle.Vehicle.to_rotorpy_params` with
  ``motor_model=False`` (``SE3Control`` stores ``tau_m`` and never reads it, so a vehicle without motor lag,
  the paper's, is accepted). Mass and inertia are the stack's :class:`QuadParams` (a node's overrides
  included); the geometry (rotor positions, ``rotor_directions``, ``k_m / k_eta``) and RotorPy's attitude
  gains are the vehicle file's, and a ``QuadParams`` whose mixer is not the vehicle's is refused.
  ``SE3Control`` fixes ``g = 9.81``; it is set to the vehicle's gravity after construction.
- **State** (:func:`rotorpy_state`): ``x`` position, ``v`` world velocity, ``q`` the body-to-world
  quaternion ``[x, y, z, w]`` (scalar last) of our ZYX Euler angles, ``w`` the body rates (ours are body
  rates already).
- **Flat output** (:func:`flat_output`) from the reference horizon (points ``dt`` apart): ``x``, ``x_dot``,
  ``x_ddot`` from point 0; ``yaw`` point 0's, ``yaw_dot`` the forward difference of the horizon's yaw over its
  first interval (a :class:`Horizon` carries no yaw rate); jerk and snap the forward differences of its
  acceleration, ``(a1 - a0) / dt`` and ``(a2 - 2 a1 + a0) / dt^2`` (``SE3Control`` does not read them; zeros
  when the horizon is too short or has no spacing, as is ``yaw_dot``).
- **Command.** ``cmd_motor_thrusts`` (per-rotor thrust, N) in the stack's input quantity: ``u_i = f_i / k_i``
  with ``k_i`` the thrust row of the stack's mixer, so thrust itself for a rotor-thrust vehicle (the
  Hummingbird, the Crazyflie: k = 1) and ``f / k`` (omega^2) for the paper's. No saturation here: the
  command guard clips, as for every controller.

RotorPy's gains were made for its own loop (it runs its examples at 100 Hz or faster): this controller needs
the rate such a vehicle needs. No rclpy here.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from nnmpc_controller.controllers.base import ControlOutput
from quad_common import Horizon, QuadParams
from quad_common.conversions import quaternion_from_euler
from quad_common.errors import ConfigError
from quad_common.vehicle import Vehicle, load_vehicle

__all__ = ["RotorPySE3", "flat_output", "rotorpy_quad_params", "rotorpy_state"]

FloatArray = NDArray[np.float64]


def rotorpy_state(state: FloatArray) -> dict[str, FloatArray]:
    """Our 12-state -> RotorPy's state dict (``x``, ``v``, ``q`` = [x, y, z, w] body-to-world, ``w`` body rates)."""
    s = np.asarray(state, dtype=float).reshape(-1)
    if s.shape != (12,):
        raise ConfigError(f"a state must have 12 entries, got shape {np.shape(state)}")
    q = np.array(quaternion_from_euler(float(s[3]), float(s[4]), float(s[5])))
    return {"x": s[0:3].copy(), "v": s[6:9].copy(), "q": q, "w": s[9:12].copy()}


def flat_output(reference: Horizon) -> dict[str, Any]:
    """The horizon's point 0 as RotorPy's flat output, with the derivatives it lacks by forward differences."""
    acc = np.asarray(reference.acceleration, dtype=float)
    yaw = np.asarray(reference.yaw, dtype=float)
    dt, n = float(reference.dt), len(reference)
    jerk, snap, yaw_dot = np.zeros(3), np.zeros(3), 0.0
    if dt > 0.0 and n >= 2:
        jerk = (acc[1] - acc[0]) / dt
        yaw_dot = float(yaw[1] - yaw[0]) / dt
    if dt > 0.0 and n >= 3:
        snap = (acc[2] - 2.0 * acc[1] + acc[0]) / (dt * dt)
    return {
        "x": np.array(reference.position[0], dtype=float),
        "x_dot": np.array(reference.velocity[0], dtype=float),
        "x_ddot": acc[0].copy(),
        "x_dddot": jerk,
        "x_ddddot": snap,
        "yaw": float(yaw[0]),
        "yaw_dot": yaw_dot,
    }


def rotorpy_quad_params(params: QuadParams, vehicle: Vehicle | None = None) -> dict[str, Any]:
    """RotorPy's ``quad_params`` for ``SE3Control``: the vehicle's geometry and gains, the stack's mass and inertia.

    ``vehicle`` None: the shipped vehicle named by ``params.vehicle``. Raises ConfigError when the stack's
    mixer is not the vehicle's (another vehicle, or the paper's k, l, b overridden), VehicleError when RotorPy
    cannot describe the vehicle (per-rotor coefficients, thrust inputs).
    """
    vehicle = load_vehicle(params.vehicle) if vehicle is None else vehicle
    ours, theirs = params.mixer_array(), vehicle.commanded().mixer()
    if theirs.shape != ours.shape or not np.allclose(ours, theirs, rtol=1e-12, atol=0.0):
        raise ConfigError(
            f"rotorpy-se3: the stack's mixer (vehicle {params.vehicle!r}) is not vehicle {vehicle.name!r}'s; "
            "fly the vehicle file's k, l, b (and layout) or pass its Vehicle"
        )
    quad_params = vehicle.to_rotorpy_params(motor_model=False)
    quad_params.update(
        mass=params.m, Ixx=params.Ixx, Iyy=params.Iyy, Izz=params.Izz, Ixy=params.Ixy, Ixz=params.Ixz, Iyz=params.Iyz
    )
    return quad_params


class RotorPySE3:
    """RotorPy's ``SE3Control`` on our state, horizon and input quantity (stateless: ``reset`` does nothing)."""

    name = "rotorpy-se3"

    def __init__(self, params: QuadParams, vehicle: Vehicle | None = None) -> None:
        from rotorpy.controllers.quadrotor_control import SE3Control  # imported when asked for (it loads torch)

        self.params = params
        self.quad_params = rotorpy_quad_params(params, vehicle)
        self.se3 = SE3Control(self.quad_params)
        self.se3.g = params.g  # SE3Control fixes 9.81; update() reads self.g
        self._per_input = params.mixer_array()[0]  # f_i = k_i u_i

    def reset(self) -> None:
        """Nothing to forget: ``SE3Control`` keeps no state between calls."""

    def compute(self, state: FloatArray, reference: Horizon) -> ControlOutput:
        """``SE3Control.update`` on this tick; a non-finite or misshapen state gets the hover input (status says so)."""
        state = np.asarray(state, dtype=float).reshape(-1)
        if state.shape != (12,) or not np.all(np.isfinite(state)):
            return ControlOutput(u=np.array(self.params.hover_u, dtype=float), status="invalid_state")
        out = self.se3.update(reference.stamp_ns * 1e-9, rotorpy_state(state), flat_output(reference))
        thrusts = np.asarray(out["cmd_motor_thrusts"], dtype=float)
        info = {
            "thrust_n": float(out["cmd_thrust"]),
            "position_error_m": float(np.linalg.norm(state[0:3] - reference.position[0])),
        }
        return ControlOutput(u=thrusts / self._per_input, info=info)
