"""Per-tick linearisation of a dynamics model and its zero-order-hold discretisation (DESIGN.md §7, eqs. 12, 25, 29).

About an operating point (x̄, ū) that is in general not an equilibrium,

    ẋ ≈ f(x̄, ū) + A (x − x̄) + B (u − ū) = A x + B u + c,   c = f(x̄, ū) − A x̄ − B ū,

and with u held over a tick of length dt the exact discretisation of this
affine system is

    x⁺ = A_d x + B_d u + c_d,   [A_d B_d c_d] = top rows of expm(dt · [[A, B, c], [0, 0, 0]]).

Keeping c matters: dropping it treats a moving operating point as an
equilibrium. Batched over any leading axes (a horizon of operating points
for the LTV case, eq. 29). No rclpy here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from quad_common.errors import ConfigError

if TYPE_CHECKING:
    from nnmpc_controller.control.models import DynamicsModel

__all__ = ["DiscreteAffine", "affine_jacobians", "discretise_zoh", "expm_batched", "linearise"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DiscreteAffine:
    """x_{k+1} = ad x_k + bd u_k + cd, with leading batch axes when linearised along a trajectory."""

    ad: FloatArray  # (..., n, n)
    bd: FloatArray  # (..., n, m)
    cd: FloatArray  # (..., n)

    def step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        ax: FloatArray = np.einsum("...ij,...j->...i", self.ad, x)
        bu: FloatArray = np.einsum("...ij,...j->...i", self.bd, u)
        return ax + bu + self.cd


_TAYLOR = np.array([1.0 / math.factorial(k) for k in range(13)])  # exp's series to order 12
# Paterson-Stockmeyer: p(a) = B0 + a4 (B1 + a4 (B2 + c12 a4)), B_j = c_4j I + c_4j+1 a + c_4j+2 a2 + c_4j+3 a3.
_PS_COEF = np.array([_TAYLOR[4 * j + 1 : 4 * j + 4] for j in range(3)])  # (3 blocks, 3 powers a, a2, a3)


def expm_batched(m: FloatArray) -> FloatArray:
    """Matrix exponential of a batch (..., n, n) by scaling and squaring of a Taylor series.

    Scaled so that each matrix's 1-norm is at most 1/2 (bounded by the column sums of the batch's largest
    entries), the truncation error of
    order 12 is below 0.5^13 / 13! ≈ 2e-14 relative, before squaring; it
    agrees with ``scipy.linalg.expm`` to 1e-12 on the linearised models of
    this project (tested) and is several times faster on a horizon of small
    matrices (batched products, no Python loop over the batch). The series is
    evaluated by Paterson and Stockmeyer's scheme: 5 matrix products for the
    12 terms, not 11.
    """
    m = np.asarray(m, dtype=float)
    if m.size == 0:
        return m.copy()
    # A bound on every matrix's 1-norm: the column sums of the largest |entry| over the batch (one small sum).
    norm = float(np.max(np.sum(np.abs(m).reshape(-1, *m.shape[-2:]).max(axis=0), axis=0)))
    if not np.isfinite(norm):
        return np.full_like(m, np.nan)
    squarings = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    powers = np.empty((3, *m.shape))  # a, a2, a3
    a, a2 = powers[0], powers[1]
    np.multiply(m, 0.5**squarings, out=a)
    np.matmul(a, a, out=a2)
    np.matmul(a2, a, out=powers[2])
    a4 = a2 @ a2
    blocks = (_PS_COEF @ powers.reshape(3, -1)).reshape(powers.shape)
    diag = np.arange(m.shape[-1])
    blocks[..., diag, diag] += _TAYLOR[0:12:4].reshape(3, *([1] * (m.ndim - 1)))
    result: FloatArray = blocks[0] + a4 @ (blocks[1] + a4 @ (blocks[2] + _TAYLOR[12] * a4))
    for _ in range(squarings):
        result = result @ result
    return result


def discretise_zoh(a: FloatArray, b: FloatArray, c: FloatArray, dt: float) -> DiscreteAffine:
    """Exact ZOH discretisation of ẋ = A x + B u + c over ``dt`` (batched matrix exponential)."""
    a, b, c = (np.asarray(v, dtype=float) for v in (a, b, c))
    n, m = a.shape[-1], b.shape[-1]
    if a.shape[-2:] != (n, n) or b.shape[-2] != n or c.shape[-1] != n:
        raise ConfigError(f"shapes do not fit: A {a.shape}, B {b.shape}, c {c.shape}")
    batch = np.broadcast_shapes(a.shape[:-2], b.shape[:-2], c.shape[:-1])
    aug = np.zeros((*batch, n + m + 1, n + m + 1))
    aug[..., :n, :n] = a
    aug[..., :n, n : n + m] = b
    aug[..., :n, n + m] = c
    phi = expm_batched(aug * dt)
    return DiscreteAffine(phi[..., :n, :n], phi[..., :n, n : n + m], phi[..., :n, n + m])


def affine_jacobians(
    model: DynamicsModel, x_bar: FloatArray, u_bar: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A, B and the affine term c = f(x̄, ū) − A x̄ − B ū of ``model`` at (x̄, ū), single or batched (continuous time)."""
    x_bar = np.asarray(x_bar, dtype=float)
    u_bar = np.asarray(u_bar, dtype=float)
    fused = getattr(model, "f_and_jacobians", None)  # one pass when the model offers it (NeuralModel)
    if fused is not None:
        f, a, b = fused(x_bar, u_bar)
    else:
        f = model.f(x_bar, u_bar)
        a, b = model.jacobians(x_bar, u_bar)
    c = f - np.einsum("...ij,...j->...i", a, x_bar) - np.einsum("...ij,...j->...i", b, u_bar)
    return a, b, c


def linearise(model: DynamicsModel, x_bar: FloatArray, u_bar: FloatArray, dt: float) -> DiscreteAffine:
    """Jacobians of ``model`` at (x̄, ū) (single or batched), the affine term, and the ZOH discretisation."""
    return discretise_zoh(*affine_jacobians(model, x_bar, u_bar), dt)
