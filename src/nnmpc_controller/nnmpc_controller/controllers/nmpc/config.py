"""Settings of a nonlinear MPC (:class:`NMPCConfig`) and the names it accepts.

The OCP's weights, horizon, tick and rate limit are the cascade MPC's
(:class:`~nnmpc_controller.controllers.cascade_mpc.MPCConfig`) defaults, read
from there so each default has one home; only the solver settings (IPOPT's
limits, the Hessian) are this controller's own. The NMPC weights the paper's
Q, position and attitude only: no velocity weight (the cascade's
``q_velocity`` is its own addition).

Those defaults were tuned for the paper's vehicle at 10 Hz; another vehicle
gets its own from :meth:`NMPCConfig.for_vehicle` (the horizon in seconds,
the input weights and rate limit in shares of its input range per second,
no pull of roll and pitch towards level).
No rclpy here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from nnmpc_controller.controllers.cascade_mpc import MPCConfig
from quad_common import N_INPUT, N_STATE, TICK_S, QuadParams
from quad_common.errors import ConfigError
from quad_common.params import VEHICLE_HORIZON_S
from quad_common.vehicle import DEFAULT_VEHICLE

__all__ = ["HESSIANS", "LEVEL_WEIGHT", "NODE_BACKENDS", "SUCCESS_STATUSES", "VEHICLE_HORIZON_S", "NMPCConfig"]

SUCCESS_STATUSES: frozenset[str] = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level"})
"""IPOPT return statuses whose solution is commanded; any other goes to the fallback ladder."""

HESSIANS: dict[str, str] = {
    "exact": "exact Hessian of the Lagrangian (CasADi AD for a symbolic model, second-order adjoints for a NeuralModel)",
    "gauss-newton": "the cost's constant Hessian, the dynamics' curvature dropped (first derivatives only)",
    "limited-memory": "IPOPT's L-BFGS approximation (first derivatives only)",
}

NODE_BACKENDS: dict[str, str] = {
    "numpy": "the network in numpy (BLAS) behind CasADi callbacks, exact first and second derivatives (NeuralTickMap)",
    "casadi": "the network written into the CasADi MX graph (casadi_neural_dynamics), exact Hessian by AD (slow)",
}

_SHARED = MPCConfig()  # the shared defaults: horizon, tick, the paper's Q and R, the rate limit
_PAPER = QuadParams()  # the vehicle those defaults were tuned on
LEVEL_WEIGHT = 0.1  # another vehicle's weight on roll and pitch: a tenth of the paper's (see for_vehicle)


@dataclass(frozen=True)
class NMPCConfig:
    """Settings of one nonlinear MPC; validated on construction.

    The defaults of ``horizon``, ``dt``, ``q_weights`` (the paper's Q:
    ``q_position``, ``q_attitude``, 0 elsewhere), ``r_weights`` (``r_input``
    on each rotor) and ``du_max`` are :class:`MPCConfig`'s.

    Attributes:
        horizon: N, the number of ticks predicted.
        dt: tick period (s), the shooting interval.
        q_weights: diagonal of Q on the 12-state error X_k - r_k, k = 1..N.
        r_weights: diagonal of R on the input increments U_k - U_{k-1}.
        du_max: largest input change per tick per rotor (a hard constraint).
        rk4_substeps: RK4 steps per tick in the prediction.
        max_iter: IPOPT iteration limit per tick.
        tol: IPOPT convergence tolerance (``tol``).
        acceptable_tol: IPOPT's looser ``acceptable_tol``; a solve that
            stalls there for ``acceptable_iter`` iterations is still used.
        max_cpu_time_s: IPOPT ``max_cpu_time`` per tick; past it the tick fails
            over. It counts the process's CPU time, so threaded BLAS in the
            neural model's callbacks spends it faster than the wall clock
            (the node and benchmarks run single-threaded BLAS).
        hessian: a key of :data:`HESSIANS`. Gauss-Newton changes only the
            Newton steps, not the solution: IPOPT's optimality test uses the
            exact gradient and constraint Jacobian either way.
    """

    horizon: int = _SHARED.horizon
    dt: float = _SHARED.dt
    q_weights: tuple[float, ...] = (*_SHARED.q_position, *_SHARED.q_attitude, *(0.0,) * (N_STATE - 6))
    r_weights: tuple[float, ...] = (_SHARED.r_input,) * N_INPUT
    du_max: float = _SHARED.du_max
    rk4_substeps: int = 1
    max_iter: int = 100
    tol: float = 1e-6
    acceptable_tol: float = 1e-4
    max_cpu_time_s: float = 1.0
    hessian: str = "exact"

    def __post_init__(self) -> None:
        for name in ("horizon", "rk4_substeps", "max_iter"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"nmpc '{name}' = {value!r} must be an integer >= 1")
        for name in ("dt", "du_max", "tol", "acceptable_tol", "max_cpu_time_s"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not (math.isfinite(value) and value > 0)
            ):
                raise ConfigError(f"nmpc '{name}' = {value!r} must be a finite number > 0")
        for name, n in (("q_weights", N_STATE), ("r_weights", N_INPUT)):
            try:
                values = tuple(getattr(self, name))
            except TypeError:
                raise ConfigError(
                    f"nmpc '{name}' = {getattr(self, name)!r} must be a sequence of {n} weights"
                ) from None
            if len(values) != n:
                raise ConfigError(f"nmpc '{name}' has {len(values)} values, needs {n}")
            if not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0 for v in values
            ):
                raise ConfigError(f"nmpc '{name}' = {values!r}: every weight must be a finite number >= 0")
            object.__setattr__(self, name, tuple(float(v) for v in values))
        if self.hessian not in HESSIANS:
            raise ConfigError(f"nmpc 'hessian' = {self.hessian!r}: unknown; known: {', '.join(HESSIANS)}")

    @classmethod
    def for_vehicle(cls, params: QuadParams, dt: float, horizon_s: float | None = None) -> NMPCConfig:
        """The defaults for ``params``'s vehicle at tick ``dt``: the paper's unchanged, any other's derived.

        The paper's vehicle (``params.vehicle == "paper"``) gets ``NMPCConfig(dt=dt)`` at any ``dt``, as before
        (unless ``horizon_s`` is given). Another vehicle, with alpha = 0.1 s / dt and s = the paper's input
        range (9) over the vehicle's (u_max - u_min):

        - ``horizon``: ``horizon_s`` (default :data:`VEHICLE_HORIZON_S`) in ticks, at least 1;
        - ``du_max``: the paper's share of the input range per second (a third of it per 0.1 s):
          3 / (alpha s);
        - ``r_weights``: the paper's 0.1 times (alpha s)^2, so that the cost of a rate of change of the
          inputs, measured in shares of the range, weighs against the tracking error as the paper's does
          (the sums over ticks are integrals over time: a tick's Delta u shrinks as 1 / alpha);
        - ``q_weights``: the paper's on position and yaw, and a tenth of the paper's on roll and pitch
          (:data:`LEVEL_WEIGHT`). The paper's reference has no attitude, so its full weight pulls roll and pitch
          towards level against the tilt the reference's acceleration needs (on the Hummingbird at 50 Hz it
          cost 168 mm of RMSE on a 4 m/s circle of 5 m, 3.3 mm without it); with none at all the NLP is
          degenerate and IPOPT's cold start from the launcher's 1 m start below never converged (1000
          iterations at 100 Hz); with 0.1 it solves in 4 iterations (60 ms) and tracks to 12.7 mm after 5 s
          from that start. The solver settings are as they are.
        """
        if not (math.isfinite(dt) and dt > 0):
            raise ConfigError(f"nmpc 'dt' = {dt!r} must be a finite number > 0")
        if horizon_s is not None and not (math.isfinite(horizon_s) and horizon_s > 0):
            raise ConfigError(f"nmpc horizon_s = {horizon_s!r} must be a finite number > 0")
        steps = None if horizon_s is None else max(1, round(horizon_s / dt))
        if params.vehicle == DEFAULT_VEHICLE:
            return cls(dt=dt) if steps is None else cls(dt=dt, horizon=steps)
        scale = (TICK_S / dt) * (_PAPER.u_max - _PAPER.u_min) / (params.u_max - params.u_min)
        return cls(
            horizon=steps if steps is not None else max(1, round(VEHICLE_HORIZON_S / dt)),
            dt=dt,
            q_weights=(*_SHARED.q_position, LEVEL_WEIGHT, LEVEL_WEIGHT, _SHARED.q_attitude[2], *(0.0,) * (N_STATE - 6)),
            r_weights=(_SHARED.r_input * scale**2,) * N_INPUT,
            du_max=_SHARED.du_max / scale,
        )
