"""The models as CasADi expressions: the physics exactly, and the network in the graph.

- :func:`casadi_physics_dynamics`: the simulator's own ``dynamics_equations``
  on CasADi scalars; ``nmpc-nominal`` integrates it by RK4 in the graph and
  the whole NLP is expanded to ``SX`` (exact Hessian by CasADi's AD).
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
from quad_common import N_INPUT, N_STATE, QuadParams, dynamics_equations, euler_rates_of

__all__ = ["SymbolicDynamics", "casadi_neural_dynamics", "casadi_physics_dynamics", "rk4_function"]

SymbolicDynamics = Callable[[Any, Any], Any]
"""``f(x, u) -> x_dot``: CasADi column symbols (12,) and (4,) in, a (12, 1) expression out."""


def casadi_physics_dynamics(params: QuadParams) -> SymbolicDynamics:
    """The Newton-Euler right-hand side of ``quad_common.dynamics`` (DESIGN.md §3) as a CasADi expression builder.

    It is the very function the simulator integrates, ``dynamics_equations``,
    evaluated on CasADi scalars with ``casadi.sin/cos/sqrt``. CasADi's ``SX``
    and ``MX`` do not implement Python's ``abs`` (casadi 3.7), which the drag
    terms use, so the scalars go through :class:`_Scalar`, which maps it to
    ``fabs``. Aerodynamics are included when ``params.A_k > 0`` (pass
    ``params.aero_off`` for the nominal model).

    Note that ``sqrt(vx^2 + vy^2)`` of the aerodynamic lift is not
    differentiable at zero horizontal speed (its derivative is NaN there in
    CasADi): the true-model variant is for evaluation, the nominal model has
    no such term.
    """

    def f(x: Any, u: Any) -> Any:
        rhs = dynamics_equations(
            [_Scalar(x[i]) for i in range(N_STATE)],
            [_Scalar(u[i]) for i in range(N_INPUT)],
            params,
            _Scalar.lift(ca.sin),
            _Scalar.lift(ca.cos),
            _Scalar.lift(ca.sqrt),
        )
        return ca.vertcat(*(_Scalar.unwrap(v) for v in rhs))

    return f


class _Scalar:
    """A CasADi scalar expression with Python's arithmetic, ``abs`` (as ``fabs``) included."""

    __slots__ = ("e",)

    def __init__(self, e: Any) -> None:
        self.e = e

    @staticmethod
    def unwrap(v: Any) -> Any:
        return v.e if isinstance(v, _Scalar) else v

    @staticmethod
    def lift(fn: Callable[[Any], Any]) -> Callable[[Any], _Scalar]:
        return lambda v: _Scalar(fn(_Scalar.unwrap(v)))

    def __add__(self, o: Any) -> _Scalar:
        return _Scalar(self.e + _Scalar.unwrap(o))

    def __radd__(self, o: Any) -> _Scalar:
        return _Scalar(_Scalar.unwrap(o) + self.e)

    def __sub__(self, o: Any) -> _Scalar:
        return _Scalar(self.e - _Scalar.unwrap(o))

    def __rsub__(self, o: Any) -> _Scalar:
        return _Scalar(_Scalar.unwrap(o) - self.e)

    def __mul__(self, o: Any) -> _Scalar:
        return _Scalar(self.e * _Scalar.unwrap(o))

    def __rmul__(self, o: Any) -> _Scalar:
        return _Scalar(_Scalar.unwrap(o) * self.e)

    def __truediv__(self, o: Any) -> _Scalar:
        return _Scalar(self.e / _Scalar.unwrap(o))

    def __rtruediv__(self, o: Any) -> _Scalar:
        return _Scalar(_Scalar.unwrap(o) / self.e)

    def __pow__(self, o: Any) -> _Scalar:
        return _Scalar(self.e ** _Scalar.unwrap(o))

    def __neg__(self) -> _Scalar:
        return _Scalar(-self.e)

    def __pos__(self) -> _Scalar:
        return self

    def __abs__(self) -> _Scalar:
        return _Scalar(ca.fabs(self.e))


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
