"""Central finite differences of x_dot = f(x, u), the reference the analytic Jacobians are checked against."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def central_differences(
    f: Callable[[np.ndarray, np.ndarray], np.ndarray], x: np.ndarray, u: np.ndarray, h: float = 1e-6
) -> tuple[np.ndarray, np.ndarray]:
    """(∂f/∂x, ∂f/∂u) at one state (12,) and input (4,), one column per perturbed coordinate."""
    z = np.concatenate([x, u])
    cols = []
    for i in range(z.size):
        dz = np.zeros(z.size)
        dz[i] = h
        cols.append((f((z + dz)[: x.size], (z + dz)[x.size :]) - f((z - dz)[: x.size], (z - dz)[x.size :])) / (2 * h))
    jac = np.stack(cols, 1)
    return jac[:, : x.size], jac[:, x.size :]
