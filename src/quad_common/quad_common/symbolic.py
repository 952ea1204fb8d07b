"""The one dynamics function on CasADi symbols: for the nonlinear MPCs, and compiled for the simulator's loop.

- :func:`casadi_physics_dynamics`: ``dynamics_equations`` (DESIGN.md §3) on
  CasADi scalars, the right-hand side that ``nmpc-nominal`` and the true-model
  NMPC integrate in their graphs.
- :func:`compiled_rk4`: the simulator's inner loop, ``n_sub`` steps of
  :func:`~quad_common.dynamics.rk4_step_floats`, as one ``casadi.Function``
  that CasADi's virtual machine evaluates (no compiler, no generated code).
  It is built with CasADi's simplification on the fly switched off, which
  would otherwise rewrite ``(k x) / m`` as ``x`` when ``k == m``, ``x + 0`` as
  ``x`` and the like, each a last-bit (or sign-of-zero) difference. So its
  graph holds the same operations in the same order as the loop on Python
  floats, and it gives the same doubles (tested bit for bit, sign of zero
  included, on random states of every shipped vehicle and of vehicles whose
  constants coincide), about five to ten times faster: the Python loop spends
  most of a 0.1 s tick in the interpreter, 400 calls of the equations.

CasADi (pinned with the project) is imported when one of these is first
called, not with ``quad_common``. No rclpy here.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quad_common.dynamics import N_INPUT, N_STATE, dynamics_equations
from quad_common.params import QuadParams

__all__ = ["CompiledRK4", "casadi_physics_dynamics", "compiled_rk4"]


def casadi_physics_dynamics(params: QuadParams) -> Callable[[Any, Any], Any]:
    """The Newton-Euler right-hand side of ``quad_common.dynamics`` (DESIGN.md §3) as a CasADi expression builder.

    ``f(x, u)`` takes CasADi columns (12,) and (4,) (``SX`` or ``MX``) and
    returns the (12, 1) expression of x_dot. It is the very function the
    simulator integrates, ``dynamics_equations``, evaluated on CasADi scalars
    with ``casadi.sin/cos/sqrt``. CasADi's ``SX`` and ``MX`` do not implement
    Python's ``abs`` (casadi 3.7), which the drag terms use, so the scalars go
    through a wrapper that maps it to ``fabs``. Aerodynamics are included when
    ``params.A_k > 0`` (pass ``params.aero_off`` for the nominal model).

    Note that ``sqrt(vx^2 + vy^2)`` of the aerodynamic lift is not
    differentiable at zero horizontal speed (its derivative is NaN there in
    CasADi): the true-model variant is for evaluation, the nominal model has
    no such term.
    """
    import casadi as ca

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


class CompiledRK4:
    """``n_sub`` RK4 steps of ``h`` with the input (and disturbance) held, as one CasADi function.

    ``states(x, u, d)`` returns every step's state, (12, n_sub); ``tick(x, u,
    d)`` only the last one and the lowest height on the way, what the simulator
    needs for its ground contact, in less time. ``x`` (12), ``u`` (4) and ``d``
    (6, or None when built without a disturbance) are sequences of floats.
    Bit for bit ``n_sub`` calls of :func:`~quad_common.dynamics.rk4_step_floats`
    while the state stays finite; a non-finite value comes out as NaN or inf
    (where the float loop may raise instead), so check before trusting it.
    """

    def __init__(self, params: QuadParams, h: float, n_sub: int, disturbed: bool) -> None:
        import casadi as ca

        if not (math.isfinite(h) and h > 0.0) or n_sub < 1:
            raise ValueError(f"compiled_rk4 needs h > 0 and n_sub >= 1, got h = {h!r}, n_sub = {n_sub!r}")
        self.h, self.n_sub, self.disturbed = h, n_sub, disturbed
        self._no_d = [0.0] * 6
        # Every operation of the float loop, as written. The option is CasADi's, process-wide: built under _LOCK so
        # that two of these do not interleave; a graph some other thread builds meanwhile is built without
        # simplification too (the same expressions, unsimplified).
        with _LOCK:
            simplifying = ca.GlobalOptions.getSimplificationOnTheFly()
            ca.GlobalOptions.setSimplificationOnTheFly(False)
            try:
                self._build(ca, params)
            finally:
                ca.GlobalOptions.setSimplificationOnTheFly(simplifying)

    def _build(self, ca: Any, params: QuadParams) -> None:
        h, n_sub, disturbed = self.h, self.n_sub, self.disturbed
        f = casadi_physics_dynamics(params)
        x, u = ca.SX.sym("x", N_STATE), ca.SX.sym("u", N_INPUT)
        d = ca.SX.sym("d", 6)
        half, sixth = 0.5 * h, h / 6.0  # computed in Python, as rk4_step_floats does

        def k(s: list[Any]) -> list[Any]:
            out = f(ca.vertcat(*s), u)
            return [out[i] + d[i - 6] if disturbed and i >= 6 else out[i] for i in range(N_STATE)]

        s = [x[i] for i in range(N_STATE)]
        k1 = k(s)
        k2 = k([a + half * b for a, b in zip(s, k1)])
        k3 = k([a + half * b for a, b in zip(s, k2)])
        k4 = k([a + h * b for a, b in zip(s, k3)])
        end = [a + sixth * (((b1 + 2.0 * b2) + 2.0 * b3) + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4)]
        step = ca.Function("rk4_step", [x, u, d], [ca.vertcat(*end)])
        steps = step.mapaccum("rk4_steps", n_sub)  # the state accumulates; u and d are given per step
        x0, u_held, d_held = ca.MX.sym("x", N_STATE), ca.MX.sym("u", N_INPUT), ca.MX.sym("d", 6)
        held = steps(x0, ca.repmat(u_held, 1, n_sub), ca.repmat(d_held, 1, n_sub))
        self._states = ca.Function("rk4_states", [x0, u_held, d_held], [held])
        # The tick's end and the lowest height on the way, on SX (the graph expanded: no MX nodes to visit);
        # the whole path out as a numpy array would cost a third of the call.
        self._tick = ca.Function("rk4_tick", [x0, u_held, d_held], [held[:, -1], ca.mmin(held[2, :])]).expand()

    def _d(self, d: Any) -> Any:
        if (d is not None) != self.disturbed:
            raise ValueError(f"built {'with' if self.disturbed else 'without'} a disturbance, called otherwise")
        return self._no_d if d is None else d

    def states(self, x: Any, u: Any, d: Any = None) -> NDArray[np.float64]:
        """Every step's state (12, n_sub), from ``x`` with ``u`` (and ``d``) held."""
        out: NDArray[np.float64] = self._states(x, u, self._d(d)).full()
        return out

    def tick(self, x: Any, u: Any, d: Any = None) -> tuple[NDArray[np.float64], float]:
        """The last step's state (12,) and the lowest height z over the steps (the simulator's ground check).

        A state that leaves the finite numbers on the way stays non-finite to the end (x + h k of an inf or a
        NaN is one), so checking the end state is checking every step; the lowest height is then meaningless.
        """
        end, low = self._tick(x, u, self._d(d))
        return np.asarray(end.full()).reshape(N_STATE), float(low)


_BUILT: OrderedDict[tuple[Any, ...], CompiledRK4] = OrderedDict()
_KEEP = 8  # the last ones used: a process flies one vehicle at one rate, and each holds 5-10 MB


def compiled_rk4(params: QuadParams, h: float, n_sub: int, disturbed: bool) -> CompiledRK4:
    """The :class:`CompiledRK4` of these arguments, built once per process (30-60 ms here) and then shared.

    Keyed by the parameters' values (a mixer given as lists too: a ``QuadParams`` need not be hashable)."""
    key = (_values(params), float(h), int(n_sub), bool(disturbed))
    with _LOCK:
        built = _BUILT.get(key)
        if built is not None:
            _BUILT.move_to_end(key)
            return built
    built = CompiledRK4(params, h, n_sub, disturbed)
    with _LOCK:
        _BUILT[key] = built
        while len(_BUILT) > _KEEP:
            _BUILT.popitem(last=False)
    return built


_LOCK = threading.Lock()


def _values(params: QuadParams) -> tuple[Any, ...]:
    """The parameters as a hashable tuple, the mixer's rows as tuples; a value's type kept (1 and 1.0 and -0.0 and
    0.0 are not one key: their arithmetic can differ in the sign of a zero)."""
    out: list[Any] = []
    for f in dataclasses.fields(params):
        value = getattr(params, f.name)
        if f.name == "mixer" and value is not None:
            value = tuple(tuple((type(v), v, math.copysign(1.0, v)) for v in row) for row in value)
        elif isinstance(value, float):
            value = (type(value), value, math.copysign(1.0, value))
        else:
            value = (type(value), value)
        out.append(value)
    return tuple(out)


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
        import casadi as ca  # imported already by whoever built the expression: a lookup here

        return _Scalar(ca.fabs(self.e))
