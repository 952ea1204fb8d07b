"""The condensed MPC quadratic program of the paper's eqs. (18)-(22), in the input increments Δu, solved by OSQP.

Prediction over N ticks of the (linear time-varying, affine) model
x_{k+1} = A_k x_k + B_k u_k + c_k, with u_k = u_{-1} + Σ_{i ≤ min(k, Nu-1)} Δu_i
(or, with move blocking, the sum over the increments whose step s_i ≤ k),
and outputs y_k = C x_k (k = 1..N), is Y = Y0 + M ΔU: Y0 the free response
(u held at u_{-1}), M the sensitivity (eq. 20, here for the LTV case). The
problem

    min ‖R̄ − Y0 − M ΔU‖²_Q + ‖ΔU‖²_R
    s.t. Δu_min ≤ ΔU ≤ Δu_max,  u_min − u_{-1} ≤ H ΔU ≤ u_max − u_{-1},  y_min ≤ Y0 + M ΔU ≤ y_max (optional)

is eq. (21) with W = 2 (MᵀQM + R) and c = −2 MᵀQ (R̄ − Y0) (eq. 22). OSQP
is set up once, with every entry of P and A in the sparsity pattern (they
are dense), and each tick only updates the values and bounds, warm-started
from the previous solution shifted by one tick. The status is returned by
name; anything but ``solved`` is the caller's to handle (the fallback
ladder). No rclpy here.
"""

from __future__ import annotations

import math
import signal
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from nnmpc_controller.control.linearise import DiscreteAffine
from quad_common.errors import ConfigError

__all__ = [
    "CondensedQP",
    "PredictionBasis",
    "QPResult",
    "move_counts",
    "prediction_basis",
    "prediction_matrices",
    "shift_matrix",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
IndexArray = NDArray[np.integer[Any]]  # a sparse pattern's row or column indices (int32 or int64)


def move_counts(n_steps: int, nu: int, move_steps: IntArray | None = None) -> NDArray[np.int64]:
    """How many of the Nu increments act on the input of each step k = 0..N-1.

    Increment i takes effect at step ``move_steps[i]`` (default: step i, the
    paper's Δu_0 .. Δu_{Nu-1} on consecutive ticks) and is held afterwards.
    """
    steps = np.arange(nu) if move_steps is None else np.asarray(move_steps)
    return np.searchsorted(steps, np.arange(n_steps), side="right")


def shift_matrix(nu: int, move_steps: IntArray | None = None) -> FloatArray:
    """S (Nu, Nu) with ΔU_next = S ΔU: a plan of increments shifted by one tick (the warm start).

    Move j of the shifted plan takes effect at step s_j, i.e. at the old plan's
    step s_j + 1; its cumulative input is the old one there less the old first
    move (now applied). Consecutive moves give the plain shift.
    """
    steps = np.arange(nu) if move_steps is None else np.asarray(move_steps)
    cum = ((np.arange(nu)[None, :] >= 1) & (steps[None, :] <= steps[:, None] + 1)).astype(np.float64)
    return cum - np.vstack([np.zeros((1, nu)), cum[:-1]])


def prediction_matrices(
    dyn: DiscreteAffine,
    x0: FloatArray,
    u_prev: FloatArray,
    c_out: FloatArray,
    nu: int,
    move_steps: IntArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Free response Y0 (N p,) and sensitivity M (N p, Nu m) of the outputs y = C x over the N steps of ``dyn``.

    ``dyn`` holds N models (leading axis) for the LTV case, or one, used for every step.
    ``move_steps`` (Nu increasing steps from 0) is where each increment takes
    effect (move blocking); by default on the first Nu steps.

    The free response and every increment's sensitivity follow the same
    recursion z_{k+1} = A_k z_k + r_k, so they are one matrix Z (n, 1 + Nu m)
    stepped once per step, with every right-hand side r_k built at once.
    """
    ad, bd, cd = dyn.ad, dyn.bd, dyn.cd
    if ad.ndim == 2:
        raise ConfigError("prediction_matrices needs one model per step: stack N copies for the LTI case")
    n_steps, n = ad.shape[0], ad.shape[1]
    m = bd.shape[-1]
    rhs = np.empty((n_steps, n, 1 + nu * m))
    rhs[:, :, 0] = bd @ np.asarray(u_prev, dtype=float) + cd  # input held at u_{-1}
    rhs[0, :, 0] += ad[0] @ np.asarray(x0, dtype=float)
    lifted = _lift(rhs, ad, bd, nu, move_steps, 1)
    out = c_out @ lifted  # (N, p, 1 + Nu m)
    return out[:, :, 0].reshape(-1), out[:, :, 1:].reshape(n_steps * c_out.shape[0], nu * m)


def _lift(
    rhs: FloatArray, ad: FloatArray, bd: FloatArray, nu: int, move_steps: IntArray | None, first: int
) -> FloatArray:
    """``rhs`` (N, n, columns) with the increments' columns filled from column ``first`` on, then stepped in
    place: row k becomes z_k = A_k z_{k-1} + r_k for every column (the same products and sums as a new array).

    u_k depends on the increments that have taken effect by step k: increment i's columns are B_k from its
    step on (``move_steps``; by default the first Nu steps).
    """
    m = bd.shape[-1]
    starts = np.arange(nu) if move_steps is None else np.asarray(move_steps)
    rhs[:, :, first:] = 0.0
    for i, step in enumerate(starts.tolist()):
        rhs[step:, :, first + i * m : first + (i + 1) * m] = bd[step:]
    for k in range(1, rhs.shape[0]):
        rhs[k] += ad[k] @ rhs[k - 1]
    return rhs


@dataclass(frozen=True)
class PredictionBasis:
    """The prediction before the initial state and the disturbance are known: Y = Y0(x0, d) + M ΔU with
    Y0 = ``y_const`` + ``y_x`` x0 + ``y_d`` d (:func:`prediction_basis`)."""

    y_const: FloatArray  # (N p,): u held at u_{-1}, x0 = 0, d = 0
    y_x: FloatArray  # (N p, n): per unit of each initial state
    y_d: FloatArray  # (N p, k): per unit of each disturbance entry
    m: FloatArray  # (N p, Nu m): the sensitivity M, as prediction_matrices gives it

    def free_response(self, x0: FloatArray, d: FloatArray) -> FloatArray:
        """Y0 for this initial state and disturbance (prediction_matrices' Y0 with d's effect in each c_k)."""
        y0: FloatArray = self.y_const + self.y_x @ x0
        if self.y_d.shape[1]:
            y0 += self.y_d @ d
        return y0


def prediction_basis(
    dyn: DiscreteAffine,
    u_prev: FloatArray,
    c_out: FloatArray,
    nu: int,
    move_steps: IntArray | None,
    d_map: FloatArray,
) -> PredictionBasis:
    """:func:`prediction_matrices` with x0 and a disturbance d still free: step k's affine term is
    c_k + ``d_map[k]`` d (``d_map`` (N, n, k)). The free response's parts per unit of x0 and of d are more
    columns of the same recursion, so everything but a matrix-vector product is done before x0 and d are
    known (the real-time iteration's preparation)."""
    ad, bd, cd = dyn.ad, dyn.bd, dyn.cd
    n_steps, n = ad.shape[0], ad.shape[1]
    m, k = bd.shape[-1], d_map.shape[-1]
    first_input = 1 + n + k
    rhs = np.zeros((n_steps, n, first_input + nu * m))
    rhs[:, :, 0] = bd @ np.asarray(u_prev, dtype=float) + cd
    rhs[0, :, 1 : 1 + n] = ad[0]  # z_0 = A_0 x0 + r_0
    rhs[:, :, 1 + n : first_input] = d_map
    out = (c_out @ _lift(rhs, ad, bd, nu, move_steps, first_input)).reshape(n_steps * c_out.shape[0], -1)
    parts = [np.ascontiguousarray(v) for v in (out[:, 0], out[:, 1 : 1 + n], out[:, 1 + n : first_input])]
    sensitivity = np.ascontiguousarray(out[:, first_input:])
    sensitivity.flags.writeable = False  # CondensedQP.set_hessian keeps its P by the identity of this M
    return PredictionBasis(parts[0], parts[1], parts[2], sensitivity)


@dataclass(frozen=True)
class QPResult:
    du: FloatArray  # (Nu, m) increments; meaningful only when ok
    status: str
    iterations: int
    solve_ms: float
    objective: float

    @property
    def ok(self) -> bool:
        return self.status == "solved"


class CondensedQP:
    """Eq. (21) for fixed sizes; ``solve`` takes the tick's M, Y0, R̄ and bounds."""

    def __init__(
        self,
        n_outputs_total: int,
        nu: int,
        m: int,
        q_weights: FloatArray,
        r_weights: FloatArray,
        *,
        output_bounds: bool = False,
        max_iter: int = 4000,
        eps: float = 1e-5,
        time_limit_s: float = 0.0,
        polish: bool = True,
        move_steps: IntArray | None = None,
    ) -> None:
        self.nu, self.m = nu, m
        self.n_var = nu * m
        self.n_y = n_outputs_total
        self.q = np.asarray(q_weights, dtype=float).reshape(-1)
        self.r = np.asarray(r_weights, dtype=float).reshape(-1)
        if self.q.shape != (self.n_y,) or self.r.shape != (self.n_var,):
            raise ConfigError(
                f"weights: Q needs {self.n_y} values (got {self.q.size}), R needs {self.n_var} (got {self.r.size})"
            )
        if (
            np.any(self.q < 0)
            or np.any(self.r <= 0)
            or not (np.all(np.isfinite(self.q)) and np.all(np.isfinite(self.r)))
        ):
            raise ConfigError("weights: Q must be >= 0 and R > 0, all finite")
        self.output_bounds = output_bounds
        self._h = np.kron(np.tril(np.ones((nu, nu))), np.eye(m))  # eq. (19)
        n_con = 2 * self.n_var + (self.n_y if output_bounds else 0)
        # Fixed patterns: every upper-triangular entry of P, every entry of A (column-major for CSC).
        p_pattern = sp.csc_matrix(np.triu(np.ones((self.n_var, self.n_var))))
        a_pattern = sp.csc_matrix(np.ones((n_con, self.n_var)))
        # Where each CSC value sits in the dense matrices, as flat indices: the values are one take() a tick.
        self._p_flat = np.ravel_multi_index(_csc_order(p_pattern), (self.n_var, self.n_var))
        self._a_flat = np.ravel_multi_index(_csc_order(a_pattern), (n_con, self.n_var))
        import osqp
        from osqp.interface import SolverStatus

        self._sigint_status = int(SolverStatus.OSQP_SIGINT)

        self._solver = osqp.OSQP()
        limit = {"time_limit": time_limit_s} if time_limit_s > 0 else {}  # 0 = no limit
        self._solver.setup(
            P=p_pattern,
            q=np.zeros(self.n_var),
            A=a_pattern,
            l=-np.ones(n_con),
            u=np.ones(n_con),
            verbose=False,
            warm_starting=True,
            polishing=polish,
            max_iter=max_iter,
            eps_abs=eps,
            eps_rel=eps,
            **limit,
        )
        self._n_con = n_con
        self._shift = np.kron(shift_matrix(nu, move_steps), np.eye(m))
        # Without output bounds A = [I; H] never changes: its values are sent to OSQP once, at the first solve.
        self._a_fixed = np.vstack([np.eye(self.n_var), self._h])
        self._a_sent = False
        self._r_diag = np.diag(self.r)
        self._last: FloatArray | None = None
        self._prepared: _Hessian | None = None  # P of the next solve's M, from set_hessian
        self.setups = 1

    def set_hessian(self, m_mat: FloatArray) -> None:
        """P = 2 (MᵀQM + R) and Q M of the sensitivity ``m_mat``, computed now: the next :meth:`solve`, given
        the same M object, forms only q and the bounds (the real-time iteration's preparation, before the
        tick). They are kept by the identity of ``m_mat``, which must not be changed in place until then; any
        other solve computes P from the M it is given.
        P still goes to OSQP in the same update as q and the bounds, as for any other M: OSQP's iterates
        depend on the order of its updates (a P sent alone moved a command by 0.2 % of its range, within
        OSQP's tolerance), and this way a prepared tick solves exactly the problem an unprepared one does."""
        self._prepared = self._hessian_of(m_mat)

    def _hessian_of(self, m_mat: FloatArray) -> _Hessian:
        qm = self.q[:, None] * m_mat
        p = m_mat.T @ qm
        p += self._r_diag
        p *= 2.0
        with np.errstate(over="ignore", invalid="ignore"):  # inf - inf in a sum: reported as non-finite
            finite = math.isfinite(float(p.sum())) and math.isfinite(float(qm.sum()))
        return _Hessian(m_mat, qm, p, finite)

    def _matrix_update(self, hessian: _Hessian) -> dict[str, FloatArray]:
        """OSQP's update of P, and of A where it changed: with output bounds (A holds M), or not yet sent."""
        update = {"Px": hessian.p.take(self._p_flat)}
        if self.output_bounds:
            update["Ax"] = np.vstack([self._a_fixed, hessian.m]).take(self._a_flat)
        elif not self._a_sent:  # A = [I; H] never changes: sent once
            update["Ax"] = self._a_fixed.take(self._a_flat)
            self._a_sent = True
        return update

    def matrices(
        self,
        m_mat: FloatArray,
        y0: FloatArray,
        ref: FloatArray,
        u_prev: FloatArray,
        u_min: FloatArray,
        u_max: FloatArray,
        du_max: FloatArray,
        y_min: FloatArray | None = None,
        y_max: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """P (dense, symmetric), q, A, l, u of the tick's QP, in OSQP's form ½xᵀPx + qᵀx, l ≤ Ax ≤ u."""
        hessian = self._hessian_of(m_mat)
        q = hessian.qm.T @ (ref - y0)
        q *= -2.0
        lo, hi = self._bounds(y0, u_prev, u_min, u_max, du_max, y_min, y_max)
        a = np.vstack([self._a_fixed, m_mat]) if self.output_bounds else self._a_fixed
        return hessian.p, q, a, lo, hi

    def _bounds(
        self,
        y0: FloatArray,
        u_prev: FloatArray,
        u_min: FloatArray,
        u_max: FloatArray,
        du_max: FloatArray,
        y_min: FloatArray | None,
        y_max: FloatArray | None,
    ) -> tuple[FloatArray, FloatArray]:
        """l and u of l ≤ A ΔU ≤ u: the increments, the absolute inputs, and the outputs when bounded."""
        n_var, n_con = self.n_var, self._n_con
        lo, hi = np.empty(n_con), np.empty(n_con)
        hi[:n_var].reshape(self.nu, self.m)[:] = du_max
        lo[:n_var] = -hi[:n_var]
        lo[n_var : 2 * n_var].reshape(self.nu, self.m)[:] = u_min - u_prev
        hi[n_var : 2 * n_var].reshape(self.nu, self.m)[:] = u_max - u_prev
        if self.output_bounds:
            if y_min is None or y_max is None:
                raise ConfigError("this QP was built with output bounds: give y_min and y_max")
            lo[2 * n_var :] = y_min - y0
            hi[2 * n_var :] = y_max - y0
        return lo, hi

    def solve(
        self,
        m_mat: FloatArray,
        y0: FloatArray,
        ref: FloatArray,
        u_prev: FloatArray,
        u_min: FloatArray,
        u_max: FloatArray,
        du_max: FloatArray,
        y_min: FloatArray | None = None,
        y_max: FloatArray | None = None,
    ) -> QPResult:
        hessian, self._prepared = self._prepared, None
        if hessian is None or hessian.m is not m_mat:
            hessian = self._hessian_of(m_mat)
        finite = hessian.finite
        q = hessian.qm.T @ (ref - y0)
        q *= -2.0
        lo, hi = self._bounds(y0, u_prev, u_min, u_max, du_max, y_min, y_max)
        start = time.perf_counter()
        nan = np.full((self.nu, self.m), np.nan)
        # A sum is finite only if every term is (an overflow to inf fails too, as it should).
        with np.errstate(over="ignore", invalid="ignore"):  # inf - inf in a sum: reported as non-finite below
            finite = finite and math.isfinite(float(q.sum()))
        if not finite:
            self._last = None
            return QPResult(nan, "non-finite problem data", 0, 0.0, float("nan"))
        if np.isnan(lo).any() or np.isnan(hi).any() or (lo > hi).any():
            self._last = None
            return QPResult(nan, "invalid bounds (lower above upper)", 0, 0.0, float("nan"))
        self._solver.update(q=q, l=lo, u=hi, **self._matrix_update(hessian))  # P with them, prepared or not
        if self._last is not None:  # warm start: the last solution shifted by one tick
            shifted = self._shift @ self._last
            self._solver.warm_start(x=shifted)
        res = self._solver.solve(raise_error=False)  # statuses are handled by name below
        if res.info.status_val == self._sigint_status:
            # OSQP catches SIGINT while it solves and returns: give the user's Ctrl-C (or a launcher's stop)
            # back to Python, whose handler raises it here, instead of flying on as if nothing was asked.
            signal.raise_signal(signal.SIGINT)
        elapsed = (time.perf_counter() - start) * 1e3
        status = str(res.info.status)
        x = np.asarray(res.x, dtype=float) if res.x is not None else np.full(self.n_var, np.nan)
        if status == "solved" and np.all(np.isfinite(x)):
            self._last = x.copy()
        else:
            self._last = None
            if status == "solved":
                status = "solved but non-finite"
        obj = float(res.info.obj_val) if np.isfinite(res.info.obj_val) else float("nan")
        return QPResult(x.reshape(self.nu, self.m), status, int(res.info.iter), elapsed, obj)

    def reset(self) -> None:
        self._last = None


@dataclass(frozen=True)
class _Hessian:
    """P (dense) of the sensitivity ``m``, Q M for the linear term, and whether both are finite."""

    m: FloatArray
    qm: FloatArray
    p: FloatArray
    finite: bool


def _csc_order(pattern: sp.csc_matrix) -> tuple[IndexArray, IndexArray]:
    """Row and column indices of a CSC pattern's entries, in storage order."""
    coo = pattern.tocoo()
    # csc storage is column-major with rows sorted within a column
    order = np.lexsort((coo.row, coo.col))
    return coo.row[order], coo.col[order]
