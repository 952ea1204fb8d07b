"""The neural tick map F(x, u) in numpy: RK4 of a NeuralModel over one tick, with exact first and second derivatives.

What the CasADi callbacks of ``nmpc-node`` (:mod:`.callbacks`) evaluate. The
network and its derivatives are the model's own methods; this module adds
only the Runge-Kutta chain rule (tangents forward, adjoints backward). No
rclpy here.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from nnmpc_controller.learning.neural_ode import NeuralModel, TangentPass
from quad_common import N_INPUT, N_STATE
from quad_common.errors import ConfigError

__all__ = ["NeuralTickMap"]

FloatArray = NDArray[np.float64]

_RK4_STAGES: tuple[tuple[float, float], ...] = ((0.0, 1.0), (0.5, 2.0), (0.5, 2.0), (1.0, 1.0))  # (c_i, weight_i)
# One RK4 stage as the Hessian pass reuses it: (d zeta / d(x0, u), d f / d zeta, the tangent pass, c_i, weight_i).
_Stage = tuple[FloatArray, FloatArray, TangentPass, float, float]
# One forward pass: F (n, 12), d F / d(x, u) (n, 12, 16) and its stages in order.
_Forward = tuple[FloatArray, FloatArray, list[_Stage]]
_NZ = N_STATE + N_INPUT  # zeta = (x, u), the arguments of f


class NeuralTickMap:
    """F(x, u): RK4 of a :class:`NeuralModel` over one tick, batched over intervals, with exact derivatives.

    Why not just CasADi: the network's dense layers in CasADi's virtual
    machine (or its generated C) run at a few ns per multiply-add, and the
    exact Hessian of the NLP took about 0.85 s per IPOPT iteration on the
    shipped model; here the layers are BLAS products over all intervals and
    Runge-Kutta stages at once.

    The maths, with zeta = (x, u) (16) the argument of f and ``h = dt / substeps``:

    - f, d f / d zeta and d2(a^T f) / d zeta^2 at each stage: the model's own
      :meth:`NeuralModel.f_and_tangents` and :meth:`NeuralModel.weighted_hessian`
      (forward tangents through the layers, second-order adjoints, the
      kinematics of :mod:`quad_common.kinematics`).
    - RK4 forward pass: stage inputs x_i = x_b + c_i h k_{i-1}, k_i = f(x_i, u),
      x_next = x_b + h/6 sum w_i k_i; their tangents d zeta_i / d(x0, u) are
      propagated alongside, which gives the Jacobian of F.
    - Hessian of lambda^T F: the only non-linear operations are the
      evaluations of f, so (second-order adjoints)
      ``d2(lambda^T F) = sum_i Z_i^T [d2(abar_i^T f)(zeta_i)] Z_i`` with
      Z_i = d zeta_i / d(x0, u) and abar_i the adjoint of k_i from a reverse
      pass: per substep from the end, kbar_i = h/6 w_i xbar, then for
      i = 4..1: abar_i = kbar_i, xbar_i = A_i^T abar_i, kbar_{i-1} += c_i h xbar_i.
    """

    def __init__(self, model: NeuralModel, dt: float, substeps: int = 1) -> None:
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ConfigError(f"neural tick map substeps = {substeps!r} must be an integer >= 1")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ConfigError(f"neural tick map dt = {dt!r} must be finite and > 0")
        self.model = model
        self.h = float(dt) / substeps
        self.substeps = substeps
        self._cache_key: tuple[bytes, bytes] | None = None
        self._cache: _Forward | None = None

    # -- f on a batch ------------------------------------------------------------------------------

    def f(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """x_dot (n, 12) for x (n, 12), u (n, 4): ``NeuralModel.f``."""
        return np.asarray(self.model.f(x, u), dtype=float)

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

    def _forward(self, x: FloatArray, u: FloatArray) -> _Forward:
        """Stage data and the tangent d F / d(x, u) (n, 12, 16), cached for the last (x, u)."""
        key = (x.tobytes(), u.tobytes())
        if key == self._cache_key and self._cache is not None:
            return self._cache
        n, h = x.shape[0], self.h
        tangent = np.zeros((n, N_STATE, _NZ))
        tangent[:, :, :N_STATE] = np.eye(N_STATE)
        u_tangent = np.zeros((n, N_INPUT, _NZ))
        u_tangent[:, :, N_STATE:] = np.eye(N_INPUT)
        stages: list[_Stage] = []
        for _ in range(self.substeps):
            acc, acc_t = np.zeros_like(x), np.zeros_like(tangent)
            k = dk = None
            for c, weight in _RK4_STAGES:
                xs = x if k is None else x + c * h * k
                ts = tangent if dk is None else tangent + c * h * dk
                zeta = np.concatenate([xs, u], 1)
                z_tangent = np.concatenate([ts, u_tangent], 1)  # d zeta_i / d(x0, u), (n, 16, 16)
                k, df, tangents = self.model.f_and_tangents(zeta)
                dk = np.matmul(df, z_tangent)
                acc += weight * k
                acc_t += weight * dk
                stages.append((z_tangent, df, tangents, c, weight))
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
            kbar = [(h / 6.0) * weight * xbar for (_, _, _, _, weight) in block]
            xbar_base = xbar.copy()
            for i in range(per_sub - 1, -1, -1):
                z_tangent, df, tangents, c, _ = block[i]
                alpha = kbar[i]
                hf = self.model.weighted_hessian(tangents, alpha)
                hess += np.matmul(z_tangent.transpose(0, 2, 1), np.matmul(hf, z_tangent))
                xbar_i = np.einsum("nij,ni->nj", df[:, :, :N_STATE], alpha)
                if i > 0:
                    kbar[i - 1] = kbar[i - 1] + c * h * xbar_i
                xbar_base += xbar_i
            xbar = xbar_base
        return hess
