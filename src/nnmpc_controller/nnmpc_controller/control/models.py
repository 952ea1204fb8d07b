"""The models a controller or an evaluation can use, behind one interface.

- :class:`~nnmpc_controller.learning.neural_ode.NeuralModel`: the learned neural ODE;
- :class:`PhysicsModel`: the DESIGN.md dynamics (``quad_common.state_derivative``)
  with given parameters: the *true* model (aerodynamics on, the simulator's)
  or the *nominal* one (``params.aero_off``, no aerodynamics).

Each has ``f(x, u)`` on single states or batches, ``jacobians(x, u)`` and
``predict(x0, inputs, dt, substeps)``. No rclpy here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from nnmpc_controller.learning.neural_ode import rollout
from quad_common import N_INPUT, N_STATE, QuadParams, state_derivative

__all__ = ["DynamicsModel", "PhysicsModel", "central_difference_jacobians"]

FloatArray = NDArray[np.float64]


@runtime_checkable
class DynamicsModel(Protocol):
    """What a controller and an evaluation need of a model of x_dot = f(x, u) (12 states, 4 inputs).

    ``f`` and ``jacobians`` (A = df/dx, B = df/du) take single states or batches (..., 12) and (..., 4);
    ``predict`` integrates open loop with the inputs held per tick; ``name`` and ``model_id`` label it
    in diagnostics and results. :class:`PhysicsModel` and ``NeuralModel`` are the two implementations. A
    model may also offer ``f_and_jacobians(x, u) -> (f, A, B)`` in one pass (``NeuralModel`` does); the
    linearisation uses it when present.
    """

    name: str
    model_id: str

    def f(self, x: Any, u: Any) -> FloatArray: ...

    def jacobians(self, x: Any, u: Any) -> tuple[FloatArray, FloatArray]: ...

    def predict(self, x0: Any, inputs: Any, dt: float, substeps: int = 1) -> FloatArray: ...


def central_difference_jacobians(
    f: Callable[[FloatArray, FloatArray], FloatArray], x: Any, u: Any, fd_step: float
) -> tuple[FloatArray, FloatArray]:
    """A = df/dx (..., 12, 12) and B = df/du (..., 12, 4) of a batched ``f`` by central differences.

    One call of ``f`` on all 2 x 16 perturbations of every point; the step of each argument is ``fd_step``
    times max(1, |value|).
    """
    xs = np.asarray(x, dtype=np.float64)
    us = np.asarray(u, dtype=np.float64)
    batch = np.broadcast_shapes(xs.shape[:-1], us.shape[:-1])
    z = np.concatenate([np.broadcast_to(xs, (*batch, N_STATE)), np.broadcast_to(us, (*batch, N_INPUT))], -1).reshape(
        -1, N_STATE + N_INPUT
    )
    m = N_STATE + N_INPUT
    h = fd_step * np.maximum(1.0, np.abs(z))  # (n, m)
    pert = np.repeat(z[:, None, :], 2 * m, 1)
    idx = np.arange(m)
    pert[:, idx, idx] += h
    pert[:, m + idx, idx] -= h
    vals = f(pert[..., :N_STATE], pert[..., N_STATE:])  # (n, 2m, 12)
    jac = np.swapaxes((vals[:, :m] - vals[:, m:]) / (2.0 * h[:, :, None]), 1, 2)  # (n, 12, m)
    return jac[:, :, :N_STATE].reshape(*batch, N_STATE, N_STATE), jac[:, :, N_STATE:].reshape(*batch, N_STATE, N_INPUT)


class PhysicsModel:
    """The Newton-Euler model of DESIGN.md §3 with ``params``; Jacobians by central differences."""

    def __init__(self, params: QuadParams, name: str | None = None, fd_step: float = 1e-6) -> None:
        self.params = params
        self.name = name or ("nominal" if params.A_k == 0.0 else "true")
        self.model_id = f"physics-{self.name}-A_k={params.A_k:g}"
        self.fd_step = fd_step

    def f(self, x: Any, u: Any) -> FloatArray:
        return state_derivative(np.asarray(x, dtype=float), np.asarray(u, dtype=float), self.params)

    def jacobians(self, x: Any, u: Any) -> tuple[FloatArray, FloatArray]:
        """A (..., 12, 12), B (..., 12, 4): one batched call over all 2 x 16 perturbations."""
        return central_difference_jacobians(self.f, x, u, self.fd_step)

    def predict(self, x0: Any, inputs: Any, dt: float, substeps: int = 100) -> FloatArray:
        """Open-loop states (B, K + 1, 12); 100 sub-steps per 0.1 s tick is the simulator's 1 kHz RK4."""
        return rollout(
            self.f,
            np.asarray(x0, dtype=float),
            np.asarray(inputs, dtype=float),
            dt,
            substeps,
            lambda xs: np.stack(xs, 1),
        )
