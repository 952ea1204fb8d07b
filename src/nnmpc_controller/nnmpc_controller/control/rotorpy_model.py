"""RotorPy's own dynamics as a controller's model: what ``mpc-oracle`` knows when the plant is RotorPy.

On the builtin plant the oracle is told this project's equations with the aerodynamics on; on the RotorPy
plant it is told RotorPy's: ``Multirotor.statedot`` (its rigid body, rotor thrust and yaw moment, parasitic
drag, rotor drag, induced inflow, translational lift) evaluated on our 12-state, with Jacobians by central
differences through it. Two things of the plant stay outside the 12-state and so outside the model: the
motor lag (the rotors are taken at the speed the command asks for, RotorPy's own conversion and limits) and
the wind (still air; the oracle knows the vehicle, not the weather). RotorPy is used as a dependency, through
its public ``statedot``; nothing of it is copied. No rclpy here.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from nnmpc_controller.control.models import central_difference_jacobians
from nnmpc_controller.learning.neural_ode import rollout
from quad_common import N_INPUT, N_STATE, QuadParams
from quad_common.conversions import quaternion_from_euler
from quad_common.kinematics import euler_rate_matrix
from quad_common.vehicle import Vehicle

__all__ = ["RotorPyModel"]

FloatArray = NDArray[np.float64]


class RotorPyModel:
    """x_dot = f(x, u) of RotorPy's ``Multirotor`` for ``vehicle``, commanded as the stack commands it (``params``)."""

    def __init__(self, vehicle: Vehicle, params: QuadParams, *, aero: bool = True, fd_step: float = 1e-6) -> None:
        from rotorpy.vehicles.multirotor import Multirotor  # imported only when this model is asked for

        quad = vehicle.to_rotorpy_params(motor_model=False)
        self._thrust = params.input_quantity == "thrust"
        self._multirotor = Multirotor(
            quad, control_abstraction="cmd_motor_thrusts" if self._thrust else "cmd_motor_speeds", aero=aero
        )
        self._limits = (float(quad["rotor_speed_min"]), float(quad["rotor_speed_max"]))
        self.params = params
        self.fd_step = fd_step
        self.name = "rotorpy" if aero else "rotorpy-rigid"
        self.model_id = f"rotorpy-{vehicle.name}-{vehicle.content_hash()[:12]}{'' if aero else '-no-aero'}"

    def _one(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """f of one state and input through RotorPy's ``statedot`` (rotors at the commanded speed, still air)."""
        u = np.clip(u, self.params.u_min, self.params.u_max)
        control = {"cmd_motor_thrusts": u} if self._thrust else {"cmd_motor_speeds": np.sqrt(u)}
        phi, theta, psi = (float(a) for a in x[3:6])
        rstate = {
            "x": x[0:3],
            "v": x[6:9],
            "q": np.array(quaternion_from_euler(phi, theta, psi)),
            "w": x[9:12],
            "wind": np.zeros(3),
            "rotor_speeds": np.zeros(N_INPUT),
        }
        speeds = np.asarray(self._multirotor.get_cmd_motor_speeds(rstate, control), dtype=float)
        rstate["rotor_speeds"] = np.clip(speeds, *self._limits)
        out = self._multirotor.statedot(rstate, control, 0.0)
        s_dot = np.empty(N_STATE)
        s_dot[0:3] = x[6:9]
        s_dot[3:6] = euler_rate_matrix(phi, theta) @ x[9:12]
        s_dot[6:9] = out["vdot"]
        s_dot[9:12] = out["wdot"]
        return s_dot

    def f(self, x: Any, u: Any) -> FloatArray:
        """f on a single state (12,) or a batch (..., 12) with inputs (..., 4) (broadcast)."""
        xs = np.asarray(x, dtype=float)
        us = np.asarray(u, dtype=float)
        shape = np.broadcast_shapes(xs.shape[:-1], us.shape[:-1])
        xb = np.broadcast_to(xs, (*shape, N_STATE)).reshape(-1, N_STATE)
        ub = np.broadcast_to(us, (*shape, N_INPUT)).reshape(-1, N_INPUT)
        return np.array([self._one(xi, ui) for xi, ui in zip(xb, ub)]).reshape(*shape, N_STATE)

    def jacobians(self, x: Any, u: Any) -> tuple[FloatArray, FloatArray]:
        """A (..., 12, 12), B (..., 12, 4) by central differences of :meth:`f` (relative step ``fd_step``)."""
        return central_difference_jacobians(self.f, x, u, self.fd_step)

    def predict(self, x0: Any, inputs: Any, dt: float, substeps: int = 10) -> FloatArray:
        """Open-loop states (B, K + 1, 12) under inputs (B, K, 4) held per tick, RK4 with ``substeps`` per tick."""
        return rollout(
            self.f,
            np.asarray(x0, dtype=float),
            np.asarray(inputs, dtype=float),
            dt,
            substeps,
            lambda xs: np.stack(xs, 1),
        )
