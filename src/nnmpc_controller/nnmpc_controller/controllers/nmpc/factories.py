"""The two nonlinear MPC baselines of the paper, by name (``controllers.CONTROLLERS`` calls these).

- ``nmpc-node`` (:func:`make_nmpc_node`): NMPC on the same neural ODE,
  "without Jacobian linearization";
- ``nmpc-nominal`` (:func:`make_nmpc_nominal`): the "traditional NMPC" on the
  Newton-Euler model without aerodynamics (``params.aero_off``).

No rclpy here.
"""

from __future__ import annotations

import math

from nnmpc_controller.controllers.nmpc.config import NODE_BACKENDS, NMPCConfig
from nnmpc_controller.controllers.nmpc.solver import NonlinearMPC
from nnmpc_controller.controllers.nmpc.symbolic import SymbolicDynamics, casadi_neural_dynamics, casadi_physics_dynamics
from nnmpc_controller.learning.neural_ode import NeuralModel
from quad_common import QuadParams
from quad_common.errors import ConfigError

__all__ = ["make_nmpc_node", "make_nmpc_nominal"]


def _config_for(params: QuadParams, dt: float, config: NMPCConfig | None) -> NMPCConfig:
    """The vehicle's default config at tick ``dt`` (:meth:`NMPCConfig.for_vehicle`), or ``config`` if its dt agrees."""
    if config is None:
        return NMPCConfig.for_vehicle(params, dt)
    if not math.isclose(config.dt, dt, rel_tol=1e-9, abs_tol=1e-12):
        raise ConfigError(f"nmpc config dt = {config.dt} differs from the controller's tick dt = {dt}")
    return config


def make_nmpc_nominal(params: QuadParams, dt: float, config: NMPCConfig | None = None) -> NonlinearMPC:
    """The paper's "traditional NMPC": NMPC on the Newton-Euler model without aerodynamics."""
    nominal = params.aero_off
    return NonlinearMPC(
        "nmpc-nominal",
        casadi_physics_dynamics(nominal),
        params,
        _config_for(params, dt, config),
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
        raise ConfigError(f"nmpc-node backend {backend!r}: unknown; known: {', '.join(NODE_BACKENDS)}")
    if model is None:
        from nnmpc_controller.learning.artifact import load_artifact

        model = load_artifact().model
    if model.config.rigid_body is not None:
        raise ConfigError(
            f"nmpc-node: model {model.model_id} has the residual structure, which has no second-order pass "
            "nor CasADi graph; nmpc-node flies graybox or blackbox models (the NNMPC flies any)"
        )
    cfg = _config_for(params, dt, config)
    dynamics: SymbolicDynamics | NeuralModel = model if backend == "numpy" else casadi_neural_dynamics(model)
    return NonlinearMPC("nmpc-node", dynamics, params, cfg, model_id=model.model_id, expand=False)
