"""CasADi callbacks that put the numpy tick map (:class:`.tick_map.NeuralTickMap`) into the NLP.

``nmpc-node``'s dynamics constraints F(X_k, U_k) - X_{k+1} = 0 are one
:class:`StepCallback` over all N intervals; CasADi asks it for its Jacobian
(:class:`StepJacobian`, block diagonal, declared sparse so CasADi colours it
with one call per evaluation), and the IPOPT Hessian callback adds
:class:`DynamicsHessian`, the exact curvature sum_k lam_k^T d2 F_k. Every
number comes from the NeuralModel's own methods through the tick map. No
rclpy here.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from nnmpc_controller.controllers.nmpc.tick_map import NeuralTickMap
from quad_common import N_INPUT, N_STATE

__all__ = ["DynamicsHessian", "StepCallback", "StepJacobian"]

_NZ = N_STATE + N_INPUT  # zeta = (x, u), the arguments of f


class StepCallback(ca.Callback):  # type: ignore[misc]  # casadi ships no types: ca.Callback is Any
    """(X (12, N), U (4, N)) -> F column-wise (12, N), with a block-diagonal Jacobian (:class:`StepJacobian`)."""

    def __init__(self, tick: NeuralTickMap, horizon: int) -> None:
        ca.Callback.__init__(self)
        self.tick, self.horizon = tick, horizon
        self._jac: StepJacobian | None = None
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
        self._jac = StepJacobian(name, self.tick, self.horizon, opts)
        return self._jac


class StepJacobian(ca.Callback):  # type: ignore[misc]  # casadi ships no types: ca.Callback is Any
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


class DynamicsHessian(ca.Callback):  # type: ignore[misc]  # casadi ships no types: ca.Callback is Any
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
