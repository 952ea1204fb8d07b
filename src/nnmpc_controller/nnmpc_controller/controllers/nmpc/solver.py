"""The nonlinear MPC itself: the multiple-shooting NLP built once, one warm-started IPOPT solve per tick.

The optimal control problem (direct multiple shooting), solved every tick::

    min_{X_1..X_N, U_0..U_{N-1}}  sum_{k=1}^{N} ||X_k - r_k||_Q^2 + sum_{k=0}^{N-1} ||U_k - U_{k-1}||_R^2
    s.t.  X_{k+1} = F(X_k, U_k),  k = 0..N-1,   X_0 = x0 (the measured state)
          u_min <= U_k <= u_max
          -du_max <= U_k - U_{k-1} <= du_max,   U_{-1} = u_prev (the input applied last tick)

``F`` is ``rk4_substeps`` classical Runge-Kutta steps of ``f`` over one tick
``dt`` with ``U_k`` held (the plant's zero-order hold). ``r_k`` is the
reference state ``k`` ticks ahead: position, yaw in the psi slot, velocity,
all other entries 0. Keeping every ``X_k`` as a decision variable (rather
than substituting the rollout) keeps the nonlinearity local to one tick, so
Newton's method behaves well from a shifted warm start, and the KKT matrix
is banded.

The solver is built once: ``x0``, ``u_prev`` and the ``N x 12`` reference are
NLP parameters. Each tick is warm-started from the previous primal-dual
solution shifted by one tick (IPOPT's warm-start mode with the shifted bound
and constraint multipliers, barrier started at 1e-3). Only
:data:`.config.SUCCESS_STATUSES` count as a solution; anything else
(iteration or CPU-time limit, restoration failure, an exception, a
non-finite vector, a non-finite measured state) goes to the shared
:class:`FallbackLadder`, so a raw failed solver vector is never commanded,
and the status is returned with the command. No rclpy here.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Mapping
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from nnmpc_controller.controllers.base import ControlOutput
from nnmpc_controller.controllers.fallback import FallbackLadder
from nnmpc_controller.controllers.nmpc.callbacks import DynamicsHessian, StepCallback
from nnmpc_controller.controllers.nmpc.config import SUCCESS_STATUSES, NMPCConfig
from nnmpc_controller.controllers.nmpc.symbolic import SymbolicDynamics, rk4_function
from nnmpc_controller.controllers.nmpc.tick_map import NeuralTickMap
from nnmpc_controller.learning.neural_ode import NeuralModel
from quad_common import N_INPUT, N_STATE, Horizon, QuadParams
from quad_common.errors import ConfigError

__all__ = ["NonlinearMPC"]

FloatArray = NDArray[np.float64]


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
            self._step_map: Any = StepCallback(self._tick, n)
            self.expand = False
        elif callable(model):
            self.expand = bool(expand)
            self._step_map = rk4_function(model, cfg.dt, cfg.rk4_substeps, ca.SX if self.expand else ca.MX).map(n)
        else:
            raise ConfigError(
                f"nmpc model: need a dynamics callable f(x, u) or a NeuralModel, got {type(model).__name__}"
            )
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
        ipopt = _ipopt_options(cfg)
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
            if cfg.hessian == "exact" and self._tick is not None:
                self._dyn_hess = DynamicsHessian(self._tick, n)
                hess = hess + self._dyn_hess(starts, us, ca.reshape(lam_g[: N_STATE * n], N_STATE, n))
            else:
                ipopt["hessian_constant"] = "yes"
            opts["hess_lag"] = ca.Function(
                "nlp_hess_l", [w, p, lam_f, lam_g], [hess], ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]
            )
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
        self._u_prev = np.clip(np.array(self.params.hover_u, dtype=float), self._u_lo, self._u_hi)
        self._guess_x: FloatArray | None = None  # (N, 12)
        self._guess_u: FloatArray | None = None  # (N, 4)
        self._lam_x: FloatArray | None = None
        self._lam_g: FloatArray | None = None
        self.last_status = ""

    def compute(self, state: FloatArray, reference: Horizon) -> ControlOutput:
        """Solve this tick's OCP from ``state`` along ``reference``; fall back on any failure.

        The output's ``status`` is IPOPT's return status by name
        (``Solve_Succeeded``, ``Maximum_Iterations_Exceeded``, ...), or
        ``invalid_state``, ``non_finite_solution`` or ``exception: ...``, so a
        fallback's diagnostic says why (as :attr:`last_status`).
        """
        t0 = time.perf_counter()
        state = np.asarray(state, dtype=float).reshape(-1)
        status, iterations = "invalid_state", 0
        solution: tuple[FloatArray, FloatArray] | None = None
        if state.shape == (N_STATE,) and np.all(np.isfinite(state)):
            try:
                ref = self.reference_states(state, reference)
                status, iterations, solution = self._solve(state, ref)
            except Exception as exc:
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
        return ControlOutput(u=u, info=info, predicted_positions=predicted, status=status)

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
            raise ConfigError("reference horizon is empty")
        t_need = cfg.dt * np.arange(1, n + 1, dtype=np.float64)
        if npts == 1 or reference.dt <= 0:
            idx_t = np.zeros(npts)
            t_need = np.zeros(n)
        else:
            idx_t = reference.dt * np.arange(npts, dtype=np.float64)

        def interp(a: FloatArray) -> FloatArray:
            return np.interp(t_need, idx_t, a)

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
            raise ConfigError("reference horizon contains non-finite values")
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
            self._lam_x = np.concatenate(
                [_shift_blocks(self._lam_x[: N_STATE * n], N_STATE), _shift_blocks(self._lam_x[N_STATE * n :], N_INPUT)]
            )
            self._lam_g = np.concatenate(
                [_shift_blocks(self._lam_g[: N_STATE * n], N_STATE), _shift_blocks(self._lam_g[N_STATE * n :], N_INPUT)]
            )

    def _age_guess(self) -> None:
        """After a failed tick: shift the last good primal-dual guess once more (the failed iterate is discarded)."""
        if self._guess_x is not None and self._guess_u is not None:
            self._store_guess(self._guess_x, self._guess_u)


def _ipopt_options(cfg: NMPCConfig) -> dict[str, Any]:
    """IPOPT's settings for ``cfg``, before the caller's overrides."""
    return {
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
