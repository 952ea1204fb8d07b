"""Nonlinear MPC baselines solved with IPOPT through CasADi (DESIGN.md §7).

The paper compares its linearised neural-ODE MPC against two nonlinear MPCs
that keep the model's full nonlinearity inside the optimiser:

- ``nmpc-node`` (:func:`make_nmpc_node`): NMPC on the same neural ODE,
  "without Jacobian linearization";
- ``nmpc-nominal`` (:func:`make_nmpc_nominal`): the "traditional NMPC" on the
  Newton-Euler model without aerodynamics (``params.aero_off``).

Both are a :class:`NonlinearMPC`. The optimal control problem (direct
multiple shooting), solved every tick::

    min_{X_1..X_N, U_0..U_{N-1}}  sum_{k=1}^{N} ||X_k - r_k||_Q^2 + sum_{k=0}^{N-1} ||U_k - U_{k-1}||_R^2
    s.t.  X_{k+1} = F(X_k, U_k),  k = 0..N-1,   X_0 = x0 (the measured state)
          u_min <= U_k <= u_max
          -du_max <= U_k - U_{k-1} <= du_max,   U_{-1} = u_prev (the input applied last tick)

``F`` is ``rk4_substeps`` classical Runge-Kutta steps of ``f`` over one tick
``dt`` with ``U_k`` held (the plant's zero-order hold). ``r_k`` is the
reference state ``k`` ticks ahead: position, yaw in the psi slot, velocity,
all other entries 0; with the default ``Q`` only position (1.5, 5, 5) and
attitude (1, 1, 1) are weighted. Keeping every ``X_k`` as a decision variable
(rather than substituting the rollout) keeps the nonlinearity local to one
tick, so Newton's method behaves well from a shifted warm start, and the KKT
matrix is banded.

The solver is built once: ``x0``, ``u_prev`` and the ``N x 12`` reference are
NLP parameters. Each tick is warm-started from the previous primal-dual
solution shifted by one tick (IPOPT's warm-start mode with the shifted bound
and constraint multipliers, barrier started at 1e-3). Only
``Solve_Succeeded`` and ``Solved_To_Acceptable_Level`` count as a solution;
anything else (iteration or CPU-time limit, restoration failure, an
exception, a non-finite vector, a non-finite measured state) goes to the
shared :class:`FallbackLadder`, so a raw failed solver vector is never
commanded.

How the models get into the NLP, and why:

- physics: :func:`casadi_physics_dynamics` (the simulator's own
  ``dynamics_equations`` on CasADi symbols), RK4 in the graph, the whole NLP
  expanded to ``SX``, exact Hessian by CasADi's AD;
- neural ODE: :func:`casadi_neural_dynamics` writes the network into the
  graph exactly, but IPOPT on that graph needed about 1 s per iteration with
  the exact Hessian (dense 128-wide layers in CasADi's virtual machine; its
  generated C was no faster) and every tick ran out of time; L-BFGS was as
  slow per second and needed far more iterations. So by default the network
  runs in numpy (:class:`NeuralTickMap`) behind CasADi callbacks, with exact
  first and second derivatives (verified against CasADi's AD of the graph to
  machine precision): about 20 ms of model work per iteration.

Measured on rd1, true plant, 2-core machine shared with a training job,
single-threaded BLAS (30 s, 300 ticks): nmpc-nominal solve p50 27 ms, p99
87 ms, 2.6 IPOPT iterations per tick; nmpc-node p50 99 ms, p99 271 ms, 2.3
iterations; every tick solved. Hessian choice (20 ticks each of hover and
rd1): exact needs 1-5 iterations a tick; L-BFGS 25-87 (nominal, some ticks
failing) or runs out of time (node); Gauss-Newton (dynamics curvature
dropped) matches exact on the nominal model but cycles on the network.
No rclpy here.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from quad_common import N_INPUT, N_STATE, QuadParams, dynamics_equations
from quad_common import Horizon

from nnmpc_controller.learning.neural_ode import FEATURE_STATES, NeuralModel, rk4_held
from nnmpc_controller.controllers.base import ControlOutput
from nnmpc_controller.controllers.fallback import FallbackLadder

__all__ = [
    "HESSIANS",
    "NODE_BACKENDS",
    "NMPCConfig",
    "NeuralTickMap",
    "NonlinearMPC",
    "SUCCESS_STATUSES",
    "casadi_neural_dynamics",
    "casadi_physics_dynamics",
    "make_nmpc_node",
    "make_nmpc_nominal",
]

FloatArray = NDArray[np.float64]
SymbolicDynamics = Callable[[Any, Any], Any]
"""``f(x, u) -> x_dot``: CasADi column symbols (12,) and (4,) in, a (12, 1) expression out."""

SUCCESS_STATUSES: frozenset[str] = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level"})
HESSIANS: dict[str, str] = {
    "exact": "exact Hessian of the Lagrangian (CasADi AD for a symbolic model, second-order adjoints for a NeuralModel)",
    "gauss-newton": "the cost's constant Hessian, the dynamics' curvature dropped (first derivatives only)",
    "limited-memory": "IPOPT's L-BFGS approximation (first derivatives only)",
}

NODE_BACKENDS: dict[str, str] = {
    "numpy": "the network in numpy (BLAS) behind CasADi callbacks, exact first and second derivatives (NeuralTickMap)",
    "casadi": "the network written into the CasADi MX graph (casadi_neural_dynamics), exact Hessian by AD (slow)",
}


@dataclass(frozen=True)
class NMPCConfig:
    """Settings of one nonlinear MPC; validated on construction.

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

    horizon: int = 20
    dt: float = 0.1
    q_weights: tuple[float, ...] = (1.5, 5.0, 5.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    r_weights: tuple[float, ...] = (0.1, 0.1, 0.1, 0.1)
    du_max: float = 3.0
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
                raise ValueError(f"nmpc '{name}' = {value!r} must be an integer >= 1")
        for name in ("dt", "du_max", "tol", "acceptable_tol", "max_cpu_time_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
                raise ValueError(f"nmpc '{name}' = {value!r} must be a finite number > 0")
        for name, n in (("q_weights", N_STATE), ("r_weights", N_INPUT)):
            try:
                values = tuple(getattr(self, name))
            except TypeError:
                raise ValueError(f"nmpc '{name}' = {getattr(self, name)!r} must be a sequence of {n} weights") from None
            if len(values) != n:
                raise ValueError(f"nmpc '{name}' has {len(values)} values, needs {n}")
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0 for v in values):
                raise ValueError(f"nmpc '{name}' = {values!r}: every weight must be a finite number >= 0")
            object.__setattr__(self, name, tuple(float(v) for v in values))
        if self.hessian not in HESSIANS:
            raise ValueError(f"nmpc 'hessian' = {self.hessian!r}: unknown; known: {', '.join(HESSIANS)}")


def casadi_physics_dynamics(params: QuadParams) -> SymbolicDynamics:
    """The Newton-Euler right-hand side of ``quad_sim`` (DESIGN.md §3) as a CasADi expression builder.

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
    def lift(fn: Callable[[Any], Any]) -> Callable[[Any], "_Scalar"]:
        return lambda v: _Scalar(fn(_Scalar.unwrap(v)))

    def __add__(self, o: Any) -> "_Scalar":
        return _Scalar(self.e + _Scalar.unwrap(o))

    def __radd__(self, o: Any) -> "_Scalar":
        return _Scalar(_Scalar.unwrap(o) + self.e)

    def __sub__(self, o: Any) -> "_Scalar":
        return _Scalar(self.e - _Scalar.unwrap(o))

    def __rsub__(self, o: Any) -> "_Scalar":
        return _Scalar(_Scalar.unwrap(o) - self.e)

    def __mul__(self, o: Any) -> "_Scalar":
        return _Scalar(self.e * _Scalar.unwrap(o))

    def __rmul__(self, o: Any) -> "_Scalar":
        return _Scalar(_Scalar.unwrap(o) * self.e)

    def __truediv__(self, o: Any) -> "_Scalar":
        return _Scalar(self.e / _Scalar.unwrap(o))

    def __rtruediv__(self, o: Any) -> "_Scalar":
        return _Scalar(_Scalar.unwrap(o) / self.e)

    def __pow__(self, o: Any) -> "_Scalar":
        return _Scalar(self.e ** _Scalar.unwrap(o))

    def __neg__(self) -> "_Scalar":
        return _Scalar(-self.e)

    def __pos__(self) -> "_Scalar":
        return self

    def __abs__(self) -> "_Scalar":
        return _Scalar(ca.fabs(self.e))


def casadi_neural_dynamics(model: NeuralModel) -> SymbolicDynamics:
    """The neural ODE of ``model`` written into the CasADi graph, exactly as ``NeuralModel.f``.

    Features ``z = (concat(x[FEATURE_STATES], u) - in_mean) * (1 / in_std)``;
    hidden layers ``h <- tanh(W h + b)``; linear last layer; output
    ``y = out_mean + out_std * (W_L h + b_L)``. Black-box: ``x_dot = y`` (12).
    Gray-box: ``x_dot = [v, W(eta) omega, y]`` with the Euler-rate matrix
    ``W`` of ``neural_ode.euler_kinematics`` (``tan`` and ``1/cos`` of theta).
    The weights enter as dense ``DM`` constants, so on ``MX`` symbols each
    layer is one matrix-vector product node.
    """
    weights = [ca.DM(w) for w in model.weights]
    biases = [ca.DM(b) for b in model.biases]
    in_mean, in_scale = ca.DM(model._in_mean), ca.DM(model._in_scale)
    out_mean, out_std = ca.DM(model._out_mean), ca.DM(model._out_std)
    feature_idx = list(FEATURE_STATES)
    blackbox = model.config.structure == "blackbox"

    def f(x: Any, u: Any) -> Any:
        h = (ca.vertcat(x[feature_idx], u) - in_mean) * in_scale
        for w, b in zip(weights[:-1], biases[:-1]):
            h = ca.tanh(ca.mtimes(w, h) + b)
        y = out_mean + out_std * (ca.mtimes(weights[-1], h) + biases[-1])
        if blackbox:
            return y
        phi, theta = x[3], x[4]
        p, q, r = x[9], x[10], x[11]
        sf, cf, ct, tt = ca.sin(phi), ca.cos(phi), ca.cos(theta), ca.tan(theta)
        eta_dot = ca.vertcat(p + sf * tt * q + cf * tt * r, cf * q - sf * r, (sf * q + cf * r) / ct)
        return ca.vertcat(x[6:9], eta_dot, y)

    return f


class NonlinearMPC:
    """Multiple-shooting NMPC, one IPOPT solve per tick, the NLP built once.

    Args:
        name: the controller's name (``nmpc-nominal``, ``nmpc-node``).
        model: the continuous dynamics, either as ``f(x, u)`` building a
            CasADi expression of x_dot (see :func:`casadi_physics_dynamics`,
            :func:`casadi_neural_dynamics`), integrated by RK4 in the graph,
            or a :class:`NeuralModel`, integrated by :class:`NeuralTickMap`
            in numpy with exact first and second derivatives (the same
            problem, some 30 times faster per iteration than the network in
            the CasADi graph).
        params: the vehicle: input bounds, hover input, fallback controller.
        config: the OCP and solver settings.
        model_id: identifies the prediction model in logs and benchmarks.
        expand: for a symbolic model, turn the whole NLP into a scalar ``SX``
            graph (fast for the physics, whose operations are all scalar);
            ``False`` keeps the ``MX`` graph (one ``map`` over the intervals).
            Ignored for a NeuralModel.
        ipopt_options: extra IPOPT options, overriding this class's defaults.
    """

    def __init__(
        self,
        name: str,
        model: SymbolicDynamics | NeuralModel,
        params: QuadParams,
        config: NMPCConfig | None = None,
        *,
        model_id: str = "",
        expand: bool = True,
        ipopt_options: Mapping[str, Any] | None = None,
    ) -> None:
        self.name = name
        self.params = params
        self.config = config or NMPCConfig()
        self.model_id = model_id
        cfg = self.config
        n = self._n = cfg.horizon
        self._tick: NeuralTickMap | None = None
        if isinstance(model, NeuralModel):
            self._tick = NeuralTickMap(model, cfg.dt, cfg.rk4_substeps)
            self._step_map: Any = _StepCallback(self._tick, n)
            self.expand = False
        elif callable(model):
            self.expand = bool(expand)
            self._step_map = _rk4_function(model, cfg.dt, cfg.rk4_substeps, ca.SX if self.expand else ca.MX).map(n)
        else:
            raise ValueError(f"nmpc model: need a dynamics callable f(x, u) or a NeuralModel, got {type(model).__name__}")
        self._blas_limit = _single_threaded_blas() if self._tick is not None else contextlib.nullcontext
        self._ipopt_extra = dict(ipopt_options or {})
        self._u_lo = np.full(N_INPUT, params.u_min)
        self._u_hi = np.full(N_INPUT, params.u_max)
        self._solver = self._build_solver()
        self._ladder = FallbackLadder(params, cfg.dt)
        self.last_status = ""
        self.reset()

    # -- construction ----------------------------------------------------------

    def _build_solver(self) -> Any:
        """The NLP with parameters p = [x0 (12), u_prev (4), r_1..r_N (12 N)].

        Decision vector w = [vec X (12 N), vec U (4 N)] (column k of X is
        X_{k+1}, of U is U_k); constraints g = [dynamics defects (12 N),
        input increments (4 N)].
        """
        cfg, n = self.config, self._n
        xs = ca.MX.sym("X", N_STATE, n)
        us = ca.MX.sym("U", N_INPUT, n)
        p = ca.MX.sym("p", N_STATE + N_INPUT + N_STATE * n)
        x0, u_prev = p[0:N_STATE], p[N_STATE : N_STATE + N_INPUT]
        ref = ca.reshape(p[N_STATE + N_INPUT :], N_STATE, n)  # column k = r_{k+1}

        starts = ca.horzcat(x0, xs[:, : n - 1])
        defects = self._step_map(starts, us) - xs  # F(X_k, U_k) - X_{k+1} = 0
        du = us - ca.horzcat(u_prev, us[:, : n - 1])
        q = ca.repmat(ca.DM(cfg.q_weights), 1, n)
        r = ca.repmat(ca.DM(cfg.r_weights), 1, n)
        cost = ca.sum1(ca.sum2(q * (xs - ref) ** 2)) + ca.sum1(ca.sum2(r * du**2))
        w = ca.vertcat(ca.vec(xs), ca.vec(us))

        nlp = {"x": w, "p": p, "f": cost, "g": ca.vertcat(ca.vec(defects), ca.vec(du))}
        ipopt: dict[str, Any] = {
            "print_level": 0,
            "sb": "yes",
            "max_iter": cfg.max_iter,
            "tol": cfg.tol,
            "acceptable_tol": cfg.acceptable_tol,
            "acceptable_iter": 5,
            "max_cpu_time": cfg.max_cpu_time_s,
            "mu_strategy": "adaptive",
            # Warm start from the shifted previous primal-dual solution: start the
            # barrier small and barely push the guess off the bounds (measured on
            # rd1: about half the iterations of a cold start).
            "warm_start_init_point": "yes",
            "warm_start_bound_push": 1e-6,
            "warm_start_mult_bound_push": 1e-6,
            "mu_init": 1e-3,
            "hessian_approximation": "limited-memory" if cfg.hessian == "limited-memory" else "exact",
        }
        opts: dict[str, Any] = {"expand": self.expand, "print_time": False, "error_on_fail": False}
        if cfg.hessian == "gauss-newton" or (cfg.hessian == "exact" and self._tick is not None):
            # Hessian of the Lagrangian sigma * d2(cost) + sum_k lam_k^T d2 F_k, upper
            # triangle (IPOPT's convention). The cost part is constant (the cost is
            # quadratic in w); Gauss-Newton keeps only it, so no second derivative of
            # the model is taken; the exact neural variant adds the dynamics part.
            lam_f = ca.MX.sym("lam_f")
            lam_g = ca.MX.sym("lam_g", nlp["g"].shape[0])
            hess_cost = ca.Function("h", [w, p], [ca.hessian(cost, w)[0]])(np.zeros(w.shape[0]), np.zeros(p.shape[0]))
            hess = ca.triu(lam_f * ca.sparsify(ca.DM(hess_cost)))
            if cfg.hessian == "exact":
                self._dyn_hess = _DynamicsHessian(self._tick, n)
                hess = hess + self._dyn_hess(starts, us, ca.reshape(lam_g[: N_STATE * n], N_STATE, n))
            else:
                ipopt["hessian_constant"] = "yes"
            opts["hess_lag"] = ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [hess], ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        ipopt.update(self._ipopt_extra)
        opts["ipopt"] = ipopt
        solver_name = "nmpc_" + "_".join(part for part in "".join(c if c.isalnum() else " " for c in self.name).split())
        solver = ca.nlpsol(solver_name, "ipopt", nlp, opts)
        self._lbx = np.concatenate([np.full(N_STATE * n, -np.inf), np.tile(self._u_lo, n)])
        self._ubx = np.concatenate([np.full(N_STATE * n, np.inf), np.tile(self._u_hi, n)])
        self._lbg = np.concatenate([np.zeros(N_STATE * n), np.full(N_INPUT * n, -cfg.du_max)])
        self._ubg = np.concatenate([np.zeros(N_STATE * n), np.full(N_INPUT * n, cfg.du_max)])
        return solver

    # -- the controller protocol -----------------------------------------------

    def reset(self) -> None:
        """Forget the warm start, the last input and the fallback ladder's plan."""
        self._ladder.reset()
        self._u_prev = np.full(N_INPUT, float(np.clip(self.params.hover_input, self.params.u_min, self.params.u_max)))
        self._guess_x: FloatArray | None = None  # (N, 12)
        self._guess_u: FloatArray | None = None  # (N, 4)
        self._lam_x: FloatArray | None = None
        self._lam_g: FloatArray | None = None
        self.last_status = ""

    def compute(self, state: FloatArray, reference: Horizon) -> ControlOutput:
        """Solve this tick's OCP from ``state`` along ``reference``; fall back on any failure."""
        t0 = time.perf_counter()
        state = np.asarray(state, dtype=float).reshape(-1)
        n = self._n
        status, iterations = "invalid_state", 0
        solution: tuple[FloatArray, FloatArray] | None = None
        if state.shape == (N_STATE,) and np.all(np.isfinite(state)):
            try:
                ref = self.reference_states(state, reference)
                status, iterations, solution = self._solve(state, ref)
            except Exception as exc:  # noqa: BLE001 - any solver/evaluation error is a failed tick
                status, solution = f"exception: {type(exc).__name__}: {exc}", None
        self.last_status = status
        solve_ms = 1e3 * (time.perf_counter() - t0)

        predicted = None
        if solution is not None:
            xs, us = solution
            plan = self._project_plan(us)
            u = self._ladder.accept(plan)
            level = 0
            predicted = np.vstack([state[None, 0:3], xs[:, 0:3]])
            self._store_guess(xs, plan)
        else:
            u, level = self._ladder.fail(state)  # always finite
            u = np.clip(u, self._u_lo, self._u_hi)
            self._age_guess()
        u = np.asarray(u, dtype=float).copy()
        self._u_prev = u.copy()
        info = {
            "solve_ms": float(solve_ms),
            "nlp_iterations": float(iterations),
            "fallback_level": float(level),
            "solver_ok": 1.0 if solution is not None else 0.0,
        }
        return ControlOutput(u=u, info=info, predicted_positions=predicted)

    # -- pieces of a tick ------------------------------------------------------

    def reference_states(self, state: FloatArray, reference: Horizon) -> FloatArray:
        """r_1..r_N (N, 12): the horizon resampled at t = k dt, k = 1..N (held past its end).

        Point j of the horizon is ``j * reference.dt`` after now. The yaw is
        shifted by a whole number of turns to the turn nearest the measured
        psi, so a wrapped heading is not driven around a full circle.
        """
        cfg, n = self.config, self._n
        npts = len(reference)
        if npts < 1:
            raise ValueError("reference horizon is empty")
        t_need = cfg.dt * np.arange(1, n + 1)
        if npts == 1 or reference.dt <= 0:
            idx_t = np.zeros(npts)
            t_need = np.zeros(n)
        else:
            idx_t = reference.dt * np.arange(npts)
        interp = lambda a: np.interp(t_need, idx_t, a)  # noqa: E731
        pos = np.asarray(reference.position, dtype=float)
        vel = np.asarray(reference.velocity, dtype=float)
        yaw = np.asarray(reference.yaw, dtype=float)
        ref = np.zeros((n, N_STATE))
        for i in range(3):
            ref[:, i] = interp(pos[:, i])
            ref[:, 6 + i] = interp(vel[:, i])
        yaw_r = interp(yaw)
        ref[:, 5] = yaw_r + 2.0 * math.pi * round((state[5] - yaw[0]) / (2.0 * math.pi))
        if not np.all(np.isfinite(ref)):
            raise ValueError("reference horizon contains non-finite values")
        return ref

    def _solve(self, x0: FloatArray, ref: FloatArray) -> tuple[str, int, tuple[FloatArray, FloatArray] | None]:
        n = self._n
        if self._guess_x is None or self._guess_u is None:
            guess_x, guess_u = np.repeat(x0[None, :], n, 0), np.repeat(self._u_prev[None, :], n, 0)
        else:
            guess_x, guess_u = self._guess_x, self._guess_u
        args: dict[str, Any] = {
            "x0": np.concatenate([guess_x.ravel(), guess_u.ravel()]),
            "p": np.concatenate([x0, self._u_prev, ref.ravel()]),
            "lbx": self._lbx,
            "ubx": self._ubx,
            "lbg": self._lbg,
            "ubg": self._ubg,
        }
        if self._lam_x is not None and self._lam_g is not None:
            args["lam_x0"], args["lam_g0"] = self._lam_x, self._lam_g
        with self._blas_limit():
            sol = self._solver(**args)
        stats = self._solver.stats()
        status = str(stats.get("return_status", "unknown"))
        iterations = int(stats.get("iter_count", 0))
        w = np.asarray(sol["x"], dtype=float).reshape(-1)
        if status not in SUCCESS_STATUSES:
            return status, iterations, None
        if not np.all(np.isfinite(w)):
            return "non_finite_solution", iterations, None
        lam_x = np.asarray(sol["lam_x"], dtype=float).reshape(-1)
        lam_g = np.asarray(sol["lam_g"], dtype=float).reshape(-1)
        if np.all(np.isfinite(lam_x)) and np.all(np.isfinite(lam_g)):
            self._lam_x, self._lam_g = lam_x, lam_g
        else:
            self._lam_x = self._lam_g = None
        return status, iterations, (w[: N_STATE * n].reshape(n, N_STATE), w[N_STATE * n :].reshape(n, N_INPUT))

    def _project_plan(self, us: FloatArray) -> FloatArray:
        """Clip the plan onto the constraints IPOPT satisfies only to ~1e-8: |U_k - U_{k-1}| <= du_max, then the bounds.

        Sequential: each input is clipped into the window around the
        (already projected) previous one, then into [u_min, u_max]; the window
        always contains the previous input, which is within the bounds, so
        both hold exactly.
        """
        du = self.config.du_max
        plan = np.empty_like(us)
        prev = self._u_prev
        for k in range(us.shape[0]):
            prev = np.clip(np.clip(us[k], prev - du, prev + du), self._u_lo, self._u_hi)
            plan[k] = prev
        return plan

    def _store_guess(self, xs: FloatArray, us: FloatArray) -> None:
        """Next tick's initial point: this solution shifted one tick, the last interval repeated."""
        self._guess_x = np.vstack([xs[1:], xs[-1:]])
        self._guess_u = np.vstack([us[1:], us[-1:]])
        if self._lam_x is not None and self._lam_g is not None:
            n = self._n
            self._lam_x = np.concatenate([_shift_blocks(self._lam_x[: N_STATE * n], N_STATE), _shift_blocks(self._lam_x[N_STATE * n :], N_INPUT)])
            self._lam_g = np.concatenate([_shift_blocks(self._lam_g[: N_STATE * n], N_STATE), _shift_blocks(self._lam_g[N_STATE * n :], N_INPUT)])

    def _age_guess(self) -> None:
        """After a failed tick: shift the last good primal-dual guess once more (the failed iterate is discarded)."""
        if self._guess_x is not None and self._guess_u is not None:
            self._store_guess(self._guess_x, self._guess_u)


def _single_threaded_blas() -> Callable[[], Any]:
    """A context-manager factory limiting BLAS to one thread (about 20 us per use).

    The network's products are small: a second BLAS thread gains little, and
    on a loaded 2-core machine spinning BLAS threads made the neural tick
    several times slower (measured: 22 ms vs 118 ms per IPOPT iteration's
    model work with a training job running) and spent IPOPT's CPU-time budget
    twice as fast. Without threadpoolctl (a requirement) it does nothing.
    """
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover
        return contextlib.nullcontext
    controller = ThreadpoolController()
    return lambda: controller.limit(limits=1, user_api="blas")


def _shift_blocks(v: FloatArray, size: int) -> FloatArray:
    """Drop the first block of ``size`` entries, repeat the last one."""
    return np.concatenate([v[size:], v[-size:]])


def _rk4_function(dynamics: SymbolicDynamics, dt: float, substeps: int, sym: Any) -> Any:
    """F(x, u): ``substeps`` RK4 steps of ``dynamics`` over ``dt`` with u held, as a casadi.Function."""
    x = sym.sym("x", N_STATE)
    u = sym.sym("u", N_INPUT)
    f = ca.Function("f", [x, u], [dynamics(x, u)])
    return ca.Function("rk4_step", [x, u], [rk4_held(f, x, u, dt / substeps, substeps)])


# -- the neural tick map in numpy: values, Jacobians and exact Hessians ----------------------------

_RK4_STAGES: tuple[tuple[float, float], ...] = ((0.0, 1.0), (0.5, 2.0), (0.5, 2.0), (1.0, 1.0))  # (c_i, weight_i)
_NZ = N_STATE + N_INPUT  # zeta = (x, u), the arguments of f


class NeuralTickMap:
    """F(x, u): RK4 of a :class:`NeuralModel` over one tick, batched over intervals, with exact derivatives.

    Why not just CasADi: the network's dense layers in CasADi's virtual
    machine (or its generated C) run at a few ns per multiply-add, and the
    exact Hessian of the NLP took about 0.85 s per IPOPT iteration on the
    shipped model; here the layers are BLAS products over all intervals and
    Runge-Kutta stages at once.

    The maths, with zeta = (x, u) (16) the argument of f and ``h = dt / substeps``:

    - Network: z = S zeta (feature selection and input scaling), s_0 = W_0 z + b_0,
      h_l = tanh(s_l), s_{l+1} = W_{l+1} h_l + b_{l+1}, y = out_mean + out_std * s_L.
      Forward tangents G_l = d s_l / d zeta = W_l diag(1 - h_{l-1}^2) G_{l-1}.
    - Gray-box kinematics [v, W(eta) omega]: analytic first and second
      derivatives (:func:`_kinematics`).
    - RK4 forward pass: stage inputs x_i = x_b + c_i h k_{i-1}, k_i = f(x_i, u),
      x_next = x_b + h/6 sum w_i k_i; their tangents d zeta_i / d(x0, u) are
      propagated alongside, which gives the Jacobian of F.
    - Hessian of lambda^T F: the only non-linear operations are the
      evaluations of f, so (second-order adjoints)
      ``d2(lambda^T F) = sum_i Z_i^T [d2(abar_i^T f)(zeta_i)] Z_i`` with
      Z_i = d zeta_i / d(x0, u) and abar_i the adjoint of k_i from a reverse
      pass: per substep from the end, kbar_i = h/6 w_i xbar, then for
      i = 4..1: abar_i = kbar_i, xbar_i = A_i^T abar_i, kbar_{i-1} += c_i h xbar_i.
      For one network, ``d2(beta^T y)/d zeta^2 = sum_l sum_j hbar_{l,j} tanh''(s_{l,j}) g g^T``
      (g = G_{l,j}, hbar the adjoint of h_l, tanh'' = -2 tanh (1 - tanh^2)).
    """

    def __init__(self, model: NeuralModel, dt: float, substeps: int = 1) -> None:
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"neural tick map substeps = {substeps!r} must be an integer >= 1")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"neural tick map dt = {dt!r} must be finite and > 0")
        self.model = model
        self.h = float(dt) / substeps
        self.substeps = substeps
        self._weights = [np.asarray(w, dtype=float) for w in model.weights]
        self._biases = [np.asarray(b, dtype=float) for b in model.biases]
        self._out_mean = np.asarray(model._out_mean, dtype=float)
        self._out_std = np.asarray(model._out_std, dtype=float)
        feat = list(FEATURE_STATES) + [N_STATE + j for j in range(N_INPUT)]
        scale = np.asarray(model._in_scale, dtype=float)
        self._feat_idx = np.array(feat)
        self._in_mean = np.asarray(model._in_mean, dtype=float)
        self._in_scale = scale
        # Tangents through the network live in feature space (13 directions; position
        # is not a feature), scattered into zeta = (x, u) at the end.
        self._g0 = self._weights[0] * scale  # d s_0 / d features, (width_0, 13)
        self._nf = len(feat)
        self.blackbox = model.config.structure == "blackbox"
        self._nn_rows = slice(0, N_STATE) if self.blackbox else slice(6, N_STATE)
        self._cache_key: tuple[bytes, bytes] | None = None
        self._cache: Any = None

    # -- f on a batch ------------------------------------------------------------------------------

    def _features(self, zeta: FloatArray) -> FloatArray:
        return (zeta[:, self._feat_idx] - self._in_mean) * self._in_scale

    def f(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """x_dot (n, 12) for x (n, 12), u (n, 4): the same numbers as ``NeuralModel.f``."""
        return np.asarray(self.model.f(x, u), dtype=float)

    def _f_with_tangents(self, zeta: FloatArray) -> tuple[FloatArray, FloatArray, Any]:
        """f (n, 12), df/dzeta (n, 12, 16), and what the Hessian needs: per hidden layer (h_l (n, w), G_l (w, n, 16)), kinematics."""
        n, nf = zeta.shape[0], self._nf
        s = self._features(zeta) @ self._weights[0].T + self._biases[0]
        g = np.broadcast_to(self._g0[:, None, :], (self._g0.shape[0], n, nf))
        layers: list[tuple[FloatArray, FloatArray]] = []
        for w, b in zip(self._weights[1:], self._biases[1:]):
            h = np.tanh(s)
            layers.append((h, g))
            jac = (1.0 - h * h).T[:, :, None] * g  # d h_l / d features, (width, n, 13)
            s = h @ w.T + b
            # One BLAS product for all points and directions: (out, in) @ (in, n * 13).
            g = (w @ jac.reshape(jac.shape[0], -1)).reshape(w.shape[0], n, nf)
        y = self._out_mean + self._out_std * s
        fx = np.zeros((n, N_STATE))
        df = np.zeros((n, N_STATE, _NZ))
        fx[:, self._nn_rows] = y
        df[:, self._nn_rows, self._feat_idx] = self._out_std[None, :, None] * g.transpose(1, 0, 2)
        kin_hess = None
        if not self.blackbox:
            fx[:, 0:3] = zeta[:, 6:9]
            df[:, 0:3, 6:9] = np.eye(3)
            fx[:, 3:6], df[:, 3:6, :N_STATE], kin_hess = _kinematics(zeta[:, :N_STATE])
        return fx, df, (layers, kin_hess)

    def _f_hessian(self, zeta: FloatArray, alpha: FloatArray, second: Any) -> FloatArray:
        """d2(alpha^T f)/dzeta2 (n, 16, 16) at the points whose forward data is ``second``."""
        n = zeta.shape[0]
        layers, kin_hess = second
        beta = alpha[:, self._nn_rows] * self._out_std  # adjoint of s_L, (n, n_out)
        adj_h = beta @ self._weights[-1]  # adjoint of h_{L-1}, (n, w)
        hess_feat = np.zeros((n, self._nf, self._nf))
        for l in range(len(layers) - 1, -1, -1):
            h, g = layers[l]
            d1 = 1.0 - h * h
            coef = adj_h * (-2.0 * h * d1)  # hbar * tanh''(s), (n, w)
            gt = g.transpose(1, 0, 2)  # (n, w, 13)
            hess_feat += np.matmul(gt.transpose(0, 2, 1), coef[:, :, None] * gt)
            if l > 0:
                adj_h = (adj_h * d1) @ self._weights[l]
        hess = np.zeros((n, _NZ, _NZ))
        hess[:, self._feat_idx[:, None], self._feat_idx[None, :]] = hess_feat
        if kin_hess is not None:
            hess[:, :N_STATE, :N_STATE] += kin_hess(alpha[:, 3:6])
        return hess

    # -- the tick map ------------------------------------------------------------------------------

    def step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """F(x, u) for batches x (n, 12), u (n, 4)."""
        h = self.h
        for _ in range(self.substeps):
            acc = np.zeros_like(x)
            k = None
            for c, weight in _RK4_STAGES:
                k = self.f(x if k is None else x + c * h * k, u)
                acc += weight * k
            x = x + (h / 6.0) * acc
        return x

    def _forward(self, x: FloatArray, u: FloatArray) -> Any:
        """Stage data and the tangent d F / d(x, u) (n, 12, 16), cached for the last (x, u)."""
        key = (x.tobytes(), u.tobytes())
        if key == self._cache_key:
            return self._cache
        n, h = x.shape[0], self.h
        tangent = np.zeros((n, N_STATE, _NZ))
        tangent[:, :, :N_STATE] = np.eye(N_STATE)
        u_tangent = np.zeros((n, N_INPUT, _NZ))
        u_tangent[:, :, N_STATE:] = np.eye(N_INPUT)
        stages = []
        for _ in range(self.substeps):
            acc, acc_t = np.zeros_like(x), np.zeros_like(tangent)
            k = dk = None
            for c, weight in _RK4_STAGES:
                xs = x if k is None else x + c * h * k
                ts = tangent if dk is None else tangent + c * h * dk
                zeta = np.concatenate([xs, u], 1)
                z_tangent = np.concatenate([ts, u_tangent], 1)  # d zeta_i / d(x0, u), (n, 16, 16)
                k, df, layers = self._f_with_tangents(zeta)
                dk = np.matmul(df, z_tangent)
                acc += weight * k
                acc_t += weight * dk
                stages.append((zeta, z_tangent, df, layers, c, weight))
            x = x + (h / 6.0) * acc
            tangent = tangent + (h / 6.0) * acc_t
        self._cache_key, self._cache = key, (x, tangent, stages)
        return self._cache

    def jacobian(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """d F / d(x, u), (n, 12, 16)."""
        return self._forward(x, u)[1]

    def hessian(self, x: FloatArray, u: FloatArray, lam: FloatArray) -> FloatArray:
        """d2(lam^T F) / d(x, u)^2, (n, 16, 16), for lam (n, 12)."""
        _, _, stages = self._forward(x, u)
        h = self.h
        hess = np.zeros((x.shape[0], _NZ, _NZ))
        xbar = np.asarray(lam, dtype=float)
        per_sub = len(_RK4_STAGES)
        for sub in range(self.substeps - 1, -1, -1):
            block = stages[sub * per_sub : (sub + 1) * per_sub]
            kbar = [(h / 6.0) * weight * xbar for (_, _, _, _, _, weight) in block]
            xbar_base = xbar.copy()
            for i in range(per_sub - 1, -1, -1):
                zeta, z_tangent, df, layers, c, _ = block[i]
                alpha = kbar[i]
                hf = self._f_hessian(zeta, alpha, layers)
                hess += np.matmul(z_tangent.transpose(0, 2, 1), np.matmul(hf, z_tangent))
                xbar_i = np.einsum("nij,ni->nj", df[:, :, :N_STATE], alpha)
                if i > 0:
                    kbar[i - 1] = kbar[i - 1] + c * h * xbar_i
                xbar_base += xbar_i
            xbar = xbar_base
        return hess


def _kinematics(x: FloatArray) -> tuple[FloatArray, FloatArray, Callable[[FloatArray], FloatArray]]:
    """eta_dot = W(eta) omega on a batch x (n, 12): value (n, 3), Jacobian (n, 3, 12), and a -> Hessian of a^T(.) (n, 12, 12).

    With A = s_phi q + c_phi r and B = c_phi q - s_phi r (so dA/dphi = B,
    dB/dphi = -A): eta_dot = [p + tan(theta) A, B, A / cos(theta)].
    """
    n = x.shape[0]
    phi, theta, p, q, r = x[:, 3], x[:, 4], x[:, 9], x[:, 10], x[:, 11]
    sf, cf, tt, sec = np.sin(phi), np.cos(phi), np.tan(theta), 1.0 / np.cos(theta)
    sec2 = sec * sec
    a_, b_ = sf * q + cf * r, cf * q - sf * r
    value = np.stack([p + tt * a_, b_, a_ * sec], 1)
    jac = np.zeros((n, 3, N_STATE))
    jac[:, 0, 3], jac[:, 0, 4], jac[:, 0, 9], jac[:, 0, 10], jac[:, 0, 11] = tt * b_, sec2 * a_, 1.0, tt * sf, tt * cf
    jac[:, 1, 3], jac[:, 1, 10], jac[:, 1, 11] = -a_, cf, -sf
    jac[:, 2, 3], jac[:, 2, 4], jac[:, 2, 10], jac[:, 2, 11] = b_ * sec, a_ * sec * tt, sf * sec, cf * sec

    def hessian(a: FloatArray) -> FloatArray:
        a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
        hess = np.zeros((n, N_STATE, N_STATE))
        entries = {
            (3, 3): -a0 * tt * a_ - a1 * b_ - a2 * a_ * sec,
            (3, 4): a0 * sec2 * b_ + a2 * b_ * sec * tt,
            (4, 4): 2.0 * a0 * sec2 * tt * a_ + a2 * a_ * sec * (tt * tt + sec2),
            (3, 10): a0 * tt * cf - a1 * sf + a2 * cf * sec,
            (3, 11): -a0 * tt * sf - a1 * cf - a2 * sf * sec,
            (4, 10): a0 * sec2 * sf + a2 * sf * sec * tt,
            (4, 11): a0 * sec2 * cf + a2 * cf * sec * tt,
        }
        for (i, j), v in entries.items():
            hess[:, i, j] = v
            hess[:, j, i] = v
        return hess

    return value, jac, hessian


class _StepCallback(ca.Callback):
    """(X (12, N), U (4, N)) -> F column-wise (12, N), with a block-diagonal Jacobian (:class:`_StepJacobian`)."""

    def __init__(self, tick: NeuralTickMap, horizon: int) -> None:
        ca.Callback.__init__(self)
        self.tick, self.horizon = tick, horizon
        self._jac: _StepJacobian | None = None
        self.construct("neural_tick_map", {"enable_fd": False})

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> Any:
        return ca.Sparsity.dense(N_STATE if i == 0 else N_INPUT, self.horizon)

    def get_sparsity_out(self, i: int) -> Any:
        return ca.Sparsity.dense(N_STATE, self.horizon)

    def eval(self, arg: list[Any]) -> list[Any]:
        return [ca.DM(self.tick.step(np.asarray(arg[0]).T, np.asarray(arg[1]).T).T)]

    def has_jac_sparsity(self, oind: int, iind: int) -> bool:
        return True

    def get_jac_sparsity(self, oind: int, iind: int, symmetric: bool) -> Any:
        # Declared, so CasADi colours the NLP Jacobian (one call per evaluation)
        # instead of assuming a dense dependency and seeding it many times.
        return _block_diagonal(self.horizon, N_STATE, N_STATE if iind == 0 else N_INPUT)

    def has_jacobian(self) -> bool:
        return True

    def get_jacobian(self, name: str, inames: list[str], onames: list[str], opts: dict[str, Any]) -> Any:
        self._jac = _StepJacobian(name, self.tick, self.horizon, opts)
        return self._jac


class _StepJacobian(ca.Callback):
    """d vec(F) / d vec(X) and d vec(F) / d vec(U): block diagonal, one (12, 12) and (12, 4) block per interval."""

    def __init__(self, name: str, tick: NeuralTickMap, horizon: int, opts: dict[str, Any]) -> None:
        ca.Callback.__init__(self)
        self.tick, self.horizon = tick, horizon
        self._sp_x = _block_diagonal(horizon, N_STATE, N_STATE)
        self._sp_u = _block_diagonal(horizon, N_STATE, N_INPUT)
        self.construct(name, {**opts, "enable_fd": False})

    def get_n_in(self) -> int:
        return 3  # X, U, and the nominal output

    def get_n_out(self) -> int:
        return 2

    def get_sparsity_in(self, i: int) -> Any:
        return ca.Sparsity.dense((N_STATE, N_INPUT, N_STATE)[i], self.horizon)

    def get_sparsity_out(self, i: int) -> Any:
        return self._sp_x if i == 0 else self._sp_u

    def eval(self, arg: list[Any]) -> list[Any]:
        jac = self.tick.jacobian(np.asarray(arg[0]).T, np.asarray(arg[1]).T)
        # Column-major nonzeros of a block-diagonal matrix: block k, column j, rows i.
        jx = jac[:, :, :N_STATE].transpose(0, 2, 1).ravel()
        ju = jac[:, :, N_STATE:].transpose(0, 2, 1).ravel()
        return [ca.DM(self._sp_x, jx), ca.DM(self._sp_u, ju)]


class _DynamicsHessian(ca.Callback):
    """Upper triangle of sum_k lam_k^T d2 F(X_k, U_k) in the NLP's variable order w = [vec X, vec U].

    Inputs: the shooting starts (12, N) (x0, X_1..X_{N-1}), U (4, N), the
    defect multipliers (12, N). Interval k's (16, 16) block sits on the
    variables of (X_k, U_k); for k = 0, X_0 = x0 is a parameter, so only its
    (U_0, U_0) part enters. The blocks touch disjoint variables, so each
    nonzero of the output is one entry of one block: a fixed gather.
    """

    def __init__(self, tick: NeuralTickMap, horizon: int) -> None:
        ca.Callback.__init__(self)
        self.tick, self.horizon = tick, horizon
        n = horizon
        nw = (N_STATE + N_INPUT) * n
        # Index of each zeta entry of interval k in w (-1: a parameter).
        index = np.full((n, _NZ), -1)
        for k in range(n):
            if k > 0:
                index[k, :N_STATE] = N_STATE * (k - 1) + np.arange(N_STATE)
            index[k, N_STATE:] = N_STATE * n + N_INPUT * k + np.arange(N_INPUT)
        source: dict[tuple[int, int], int] = {}  # (row, col) in w -> flat index into the (n, 16, 16) blocks
        for k in range(n):
            for i in range(_NZ):
                for j in range(_NZ):
                    r, c = int(index[k, i]), int(index[k, j])
                    if r >= 0 and c >= 0 and r <= c:
                        source[(r, c)] = (k * _NZ + i) * _NZ + j
        pairs = sorted(source)
        self._sp = ca.Sparsity.triplet(nw, nw, [r for r, _ in pairs], [c for _, c in pairs])
        nz_rows, nz_cols = self._sp.get_triplet()
        self._gather = np.array([source[(r, c)] for r, c in zip(nz_rows, nz_cols)])
        self.construct("neural_dynamics_hessian", {"enable_fd": False})

    def get_n_in(self) -> int:
        return 3

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> Any:
        return ca.Sparsity.dense((N_STATE, N_INPUT, N_STATE)[i], self.horizon)

    def get_sparsity_out(self, i: int) -> Any:
        return self._sp

    def eval(self, arg: list[Any]) -> list[Any]:
        blocks = self.tick.hessian(np.asarray(arg[0]).T, np.asarray(arg[1]).T, np.asarray(arg[2]).T)
        return [ca.DM(self._sp, blocks.reshape(-1)[self._gather])]


def _block_diagonal(n: int, rows: int, cols: int) -> Any:
    """Sparsity of ``n`` dense (rows, cols) blocks on the diagonal."""
    return ca.diagcat(*[ca.Sparsity.dense(rows, cols)] * n)


def _config_for(dt: float, config: NMPCConfig | None) -> NMPCConfig:
    """The default config at tick ``dt``, or ``config`` if its dt agrees."""
    if config is None:
        return NMPCConfig(dt=dt)
    if not math.isclose(config.dt, dt, rel_tol=1e-9, abs_tol=1e-12):
        raise ValueError(f"nmpc config dt = {config.dt} differs from the controller's tick dt = {dt}")
    return config


def make_nmpc_nominal(params: QuadParams, dt: float, config: NMPCConfig | None = None) -> NonlinearMPC:
    """The paper's "traditional NMPC": NMPC on the Newton-Euler model without aerodynamics."""
    nominal = params.aero_off
    return NonlinearMPC(
        "nmpc-nominal",
        casadi_physics_dynamics(nominal),
        params,
        _config_for(dt, config),
        model_id=f"physics-nominal-A_k={nominal.A_k:g}",
        expand=True,
    )


def make_nmpc_node(
    params: QuadParams,
    dt: float,
    model: NeuralModel | None = None,
    config: NMPCConfig | None = None,
    *,
    backend: str = "numpy",
) -> NonlinearMPC:
    """NMPC on the neural ODE itself, "without Jacobian linearization" (``model`` None: the shipped default).

    ``backend`` (a key of :data:`NODE_BACKENDS`) only changes how the same
    network and its derivatives are evaluated, not the optimisation problem.
    """
    if backend not in NODE_BACKENDS:
        raise ValueError(f"nmpc-node backend {backend!r}: unknown; known: {', '.join(NODE_BACKENDS)}")
    if model is None:
        from nnmpc_controller.learning.artifact import load_artifact

        model = load_artifact().model
    cfg = _config_for(dt, config)
    dynamics: SymbolicDynamics | NeuralModel = model if backend == "numpy" else casadi_neural_dynamics(model)
    return NonlinearMPC("nmpc-node", dynamics, params, cfg, model_id=model.model_id, expand=False)
