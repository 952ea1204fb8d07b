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

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from nnmpc_controller.control.linearise import DiscreteAffine
from quad_common.errors import ConfigError

__all__ = ["CondensedQP", "QPResult", "move_counts", "prediction_matrices", "shift_matrix"]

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
    """
    ad, bd, cd = dyn.ad, dyn.bd, dyn.cd
    if ad.ndim == 2:
        raise ConfigError("prediction_matrices needs one model per step: stack N copies for the LTI case")
    n_steps, n = ad.shape[0], ad.shape[1]
    m = bd.shape[-1]
    x = np.asarray(x0, dtype=float)
    sens = np.zeros((n, nu * m))  # d x_k / d ΔU, one block of m columns per increment
    xs = np.empty((n_steps, n))
    sens_all = np.empty((n_steps, n, nu * m))
    free = bd @ np.asarray(u_prev, dtype=float) + cd  # (N, n): input held at u_{-1}
    acting = move_counts(n_steps, nu, move_steps)
    for k in range(n_steps):
        x = ad[k] @ x + free[k]
        sens = ad[k] @ sens
        # u_k depends on the increments that have taken effect by step k
        sens.reshape(n, nu, m)[:, : acting[k], :] += bd[k][:, None, :]
        xs[k] = x
        sens_all[k] = sens
    y0 = xs @ c_out.T  # (N, p)
    rows = c_out @ sens_all  # (N, p, Nu m)
    return y0.reshape(-1), rows.reshape(n_steps * c_out.shape[0], nu * m)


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
        self._p_order = _csc_order(p_pattern)
        self._a_order = _csc_order(a_pattern)
        import osqp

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
        self._last: FloatArray | None = None
        self.setups = 1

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
        qm = self.q[:, None] * m_mat
        p = 2.0 * (m_mat.T @ qm + np.diag(self.r))
        q = -2.0 * qm.T @ (ref - y0)
        du_max = np.tile(np.broadcast_to(du_max, (self.m,)), self.nu)
        lo_u = np.tile(u_min - u_prev, self.nu)
        hi_u = np.tile(u_max - u_prev, self.nu)
        a_rows = [np.eye(self.n_var), self._h]
        lo, hi = [-du_max, lo_u], [du_max, hi_u]
        if self.output_bounds:
            if y_min is None or y_max is None:
                raise ConfigError("this QP was built with output bounds: give y_min and y_max")
            a_rows.append(m_mat)
            lo.append(y_min - y0)
            hi.append(y_max - y0)
        return p, q, np.vstack(a_rows), np.concatenate(lo), np.concatenate(hi)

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
        p, q, a, lo, hi = self.matrices(m_mat, y0, ref, u_prev, u_min, u_max, du_max, y_min, y_max)
        start = time.perf_counter()
        nan = np.full((self.nu, self.m), np.nan)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q)) and np.all(np.isfinite(a))):
            self._last = None
            return QPResult(nan, "non-finite problem data", 0, 0.0, float("nan"))
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
            self._last = None
            return QPResult(nan, "invalid bounds (lower above upper)", 0, 0.0, float("nan"))
        self._solver.update(q=q, l=lo, u=hi, Px=_csc_values(p, self._p_order), Ax=_csc_values(a, self._a_order))
        if self._last is not None:  # warm start: the last solution shifted by one tick
            shifted = self._shift @ self._last
            self._solver.warm_start(x=shifted)
        res = self._solver.solve(raise_error=False)  # statuses are handled by name below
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


def _csc_order(pattern: sp.csc_matrix) -> tuple[IndexArray, IndexArray]:
    """Row and column indices of a CSC pattern's entries, in storage order."""
    coo = pattern.tocoo()
    # csc storage is column-major with rows sorted within a column
    order = np.lexsort((coo.row, coo.col))
    return coo.row[order], coo.col[order]


def _csc_values(dense: FloatArray, order: tuple[IndexArray, IndexArray]) -> FloatArray:
    return np.asarray(dense[order[0], order[1]], dtype=np.float64)
