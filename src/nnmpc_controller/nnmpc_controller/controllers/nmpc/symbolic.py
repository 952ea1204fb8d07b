"""The models as CasADi expressions: the physics exactly, and the network in the graph.

- :func:`casadi_physics_dynamics` (from :mod:`quad_common.symbolic`, where the
  simulator's compiled loop is built from it too): the simulator's own
  ``dynamics_equations`` on CasADi scalars; ``nmpc-nominal`` integrates it by
  RK4 in the graph and the whole NLP is expanded to ``SX`` (exact Hessian by
  CasADi's AD).
- :func:`casadi_neural_dynamics`: :meth:`NeuralModel.network` applied to a
  CasADi column, so the graph holds the same layers as the numpy evaluator.
  IPOPT on that graph needed about 1 s per iteration with the exact Hessian
  (dense 128-wide layers in CasADi's virtual machine; its generated C was no
  faster), so ``nmpc-node`` runs the network in numpy behind callbacks
  (:mod:`.callbacks`) and this graph is the ``casadi`` backend and the
  reference the callbacks' derivatives are tested against (CasADi's AD).

No rclpy here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as ca

from nnmpc_controller.learning.neural_ode import FEATURE_STATES, NeuralModel, rk4_held
from quad_common import N_INPUT, N_STATE, euler_rates_of
from quad_common.symbolic import casadi_physics_dynamics

__all__ = ["SymbolicDynamics", "casadi_neural_dynamics", "casadi_physics_dynamics", "rk4_function"]

SymbolicDynamics = Callable[[Any, Any], Any]
"""``f(x, u) -> x_dot``: CasADi column symbols (12,) and (4,) in, a (12, 1) expression out."""


def casadi_neural_dynamics(model: NeuralModel) -> SymbolicDynamics:
    """The neural ODE of ``model`` written into the CasADi graph, the same function as ``NeuralModel.f``.

    The features ``concat(x[FEATURE_STATES], u)`` as a column, normalised by
    :meth:`NeuralModel.normalise`, through :meth:`NeuralModel.network` with
    ``casadi.tanh`` and column layers ``W h + b`` (the weights enter as
    dense constants, so on ``MX`` symbols each layer is one matrix-vector
    product node). Black-box: ``x_dot = y`` (12). Gray-box:
    ``x_dot = [v, W(eta) omega, y]`` with ``quad_common.euler_rates_of``.
    """
    feature_idx = list(FEATURE_STATES)
    blackbox = model.config.structure == "blackbox"

    def f(x: Any, u: Any) -> Any:
        y = model.network(model.normalise(ca.vertcat(x[feature_idx], u)), ca.tanh, _affine_column)
        if blackbox:
            return y
        eta_dot = ca.vertcat(*euler_rates_of(x[3], x[4], x[9], x[10], x[11], ca))
        return ca.vertcat(x[6:9], eta_dot, y)

    return f


def _affine_column(h: Any, w: Any, b: Any) -> Any:
    """One layer on a CasADi column: W h + b."""
    return ca.mtimes(ca.DM(w), h) + ca.DM(b)


def rk4_function(dynamics: SymbolicDynamics, dt: float, substeps: int, sym: Any) -> Any:
    """F(x, u): ``substeps`` RK4 steps of ``dynamics`` over ``dt`` with u held, as a casadi.Function."""
    x = sym.sym("x", N_STATE)
    u = sym.sym("u", N_INPUT)
    f = ca.Function("f", [x, u], [dynamics(x, u)])
    return ca.Function("rk4_step", [x, u], [rk4_held(f, x, u, dt / substeps, substeps)])
