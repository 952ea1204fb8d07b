"""The fallback ladder every MPC of the project shares, and the hold-position reference.

When an optimiser does not return a usable solution this tick (any status
but ``solved``, a time budget overrun, a non-finite vector), the controller
does not publish what the solver left behind. It steps down a ladder:

- level 0: this tick's fresh solution (``accept``);
- levels 1 .. ``max_shift`` (default 3): the last accepted plan, shifted by
  the number of ticks since it was made (its input for *now*);
- level ``max_shift + 1``: hover-hold, the geometric controller on the
  nominal model holding the position (and yaw) where the vehicle was when the
  ladder reached that level (its gains the vehicle's,
  :meth:`GeometricGains.for_vehicle`). It needs no optimiser, so it cannot fail the
  same way; it stays until a fresh solution is accepted. With a non-finite
  state there is nothing to hold: every rotor at its hover input (``hover_u``).

No rclpy here.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from nnmpc_controller.controllers.geometric import GeometricController, GeometricGains
from quad_common import Horizon, QuadParams
from quad_common.errors import ConfigError
from quad_common.params import HORIZON_STEPS

__all__ = ["HOLD_DECELERATION", "HOVER_HOLD", "FallbackLadder", "braking_horizon", "hold_position_horizon"]

FloatArray = NDArray[np.float64]


def hold_position_horizon(state: FloatArray, t_ns: int, dt: float, n_points: int = 2) -> Horizon:
    """A horizon that holds ``state``'s position and yaw at rest."""
    zeros = np.zeros((n_points, 3))
    return Horizon(
        t_ns,
        dt,
        np.repeat(np.asarray(state, dtype=float)[None, 0:3], n_points, 0),
        zeros,
        zeros,
        np.full(n_points, float(state[5])),
    )


def braking_horizon(state: FloatArray, start_ns: int, t_ns: int, dt: float, n_points: int, decel: float) -> Horizon:
    """Brake to rest along the velocity of ``state`` (latched at ``start_ns``), then hold there.

    Constant deceleration ``decel`` [m/s^2] from the latched position and
    velocity until the speed is zero, at p0 + v0 |v0| / (2 decel); yaw is held.
    Sampled from ``t_ns`` on, so the node can latch once and ask every tick.
    A vehicle at rest gets :func:`hold_position_horizon`'s horizon.
    """
    if not decel > 0:
        raise ConfigError(f"braking deceleration {decel!r} must be > 0 m/s^2")
    state = np.asarray(state, dtype=float)
    p0, v0 = state[0:3], state[6:9]
    speed = float(np.linalg.norm(v0))
    if speed < 1e-9:
        return hold_position_horizon(state, t_ns, dt, n_points)
    direction = v0 / speed
    tau = np.clip((t_ns - start_ns) * 1e-9 + dt * np.arange(n_points), 0.0, speed / decel)  # time spent braking
    travelled = speed * tau - 0.5 * decel * tau**2
    braking = tau < speed / decel
    position = p0 + travelled[:, None] * direction
    velocity = (speed - decel * tau)[:, None] * direction
    acceleration = np.where(braking[:, None], -decel * direction, 0.0)
    return Horizon(t_ns, dt, position, velocity, acceleration, np.full(n_points, float(state[5])))


HOVER_HOLD = "hover-hold"
HOLD_DECELERATION = 2.0  # m/s^2: hover-hold's braking, and the default of the node's brake-and-hold


class FallbackLadder:
    """Remembers the last good plan and says what to command when a solve fails."""

    def __init__(self, params: QuadParams, dt: float, max_shift: int = 3) -> None:
        if max_shift < 0:
            raise ConfigError(f"max_shift = {max_shift} must be >= 0")
        self.max_shift = max_shift
        self.dt = dt
        self._hold = GeometricController(params.aero_off, GeometricGains.for_vehicle(params, dt))
        self.reset()

    @property
    def hover_level(self) -> int:
        return self.max_shift + 1

    def reset(self) -> None:
        self._plan: FloatArray | None = None
        self._age = 0
        self._hold_state: FloatArray | None = None
        self.level = 0

    def accept(self, plan: FloatArray) -> FloatArray:
        """A fresh solution: ``plan`` (n, 4) absolute inputs from now on. Returns its first input (level 0)."""
        plan = np.asarray(plan, dtype=float)
        if plan.ndim != 2 or plan.shape[1] != 4 or plan.shape[0] < 1 or not np.all(np.isfinite(plan)):
            raise ConfigError(f"a plan must be a finite (n, 4) array, got shape {plan.shape}")
        self._plan, self._age, self._hold_state, self.level = plan, 0, None, 0
        return plan[0, :]

    def fail(self, state: FloatArray) -> tuple[FloatArray, int]:
        """No usable solution this tick: the command (always finite) and the ladder's level (1 .. max_shift + 1)."""
        self._age += 1
        if self._plan is not None and self._age <= self.max_shift:
            self.level = self._age
            return self._plan[min(self._age, len(self._plan) - 1)], self.level
        self.level = self.hover_level
        hover = np.array(self._hold.params.hover_u, dtype=float)
        state = np.asarray(state, dtype=float)
        if state.shape != (12,) or not np.all(np.isfinite(state)):
            return hover, self.level  # nothing to hold on to: the safe command
        if self._hold_state is None:
            self._hold_state, self._hold_ticks = state.copy(), 0
            self._hold.reset()
        # Brake to rest at HOLD_DECELERATION and hold there: a step to the latched point at speed made the
        # geometric controller saturate the rotors, and the MPC could not take back the tumbling vehicle.
        t_ns = round(self._hold_ticks * self.dt * 1e9)
        self._hold_ticks += 1
        with np.errstate(invalid="ignore", over="ignore"):
            u = self._hold.compute(
                state, braking_horizon(self._hold_state, 0, t_ns, self.dt, HORIZON_STEPS + 1, HOLD_DECELERATION)
            ).u
        return (u if np.all(np.isfinite(u)) else hover), self.level
