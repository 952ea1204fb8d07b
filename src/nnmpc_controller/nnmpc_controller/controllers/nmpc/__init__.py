"""Nonlinear MPC baselines solved with IPOPT through CasADi (DESIGN.md §7).

The paper compares its linearised neural-ODE MPC against two nonlinear MPCs
that keep the model's full nonlinearity inside the optimiser:

- ``nmpc-node`` (:func:`make_nmpc_node`): NMPC on the same neural ODE,
  "without Jacobian linearization";
- ``nmpc-nominal`` (:func:`make_nmpc_nominal`): the "traditional NMPC" on the
  Newton-Euler model without aerodynamics (``params.aero_off``).

Both are a :class:`NonlinearMPC` (the OCP is in :mod:`.solver`). One concern
per module:

- :mod:`.config`: :class:`NMPCConfig` (its OCP defaults are the cascade
  MPC's), the Hessian choices, the NODE backends, the success statuses;
- :mod:`.symbolic`: the models as CasADi expressions (the physics exactly;
  the network through ``NeuralModel.network``) and their RK4 tick;
- :mod:`.tick_map`: RK4 of a ``NeuralModel`` in numpy with exact first and
  second derivatives, from the model's own ``f_and_tangents`` and
  ``weighted_hessian``;
- :mod:`.callbacks`: the CasADi callbacks that put the tick map into the NLP;
- :mod:`.solver`: :class:`NonlinearMPC`, the NLP and the per-tick solve;
- :mod:`.factories`: the two controllers by name.

How the models get into the NLP, and why: the physics is written into the
graph (the simulator's own ``dynamics_equations`` on CasADi symbols), RK4 in
the graph, the NLP expanded to ``SX``, exact Hessian by CasADi's AD. The
network written into the graph needed about 1 s per IPOPT iteration with the
exact Hessian and every tick ran out of time; L-BFGS was as slow per second
and needed far more iterations. So by default the network runs in numpy
behind CasADi callbacks, with exact first and second derivatives (verified
against CasADi's AD of the graph to machine precision): about 20 ms of model
work per iteration.

Measured on rd1, true plant, 2-core machine shared with a training job,
single-threaded BLAS (30 s, 300 ticks): nmpc-nominal solve p50 27 ms, p99
87 ms, 2.6 IPOPT iterations per tick; nmpc-node p50 99 ms, p99 271 ms, 2.3
iterations; every tick solved. Hessian choice (20 ticks each of hover and
rd1): exact needs 1-5 iterations a tick; L-BFGS 25-87 (nominal, some ticks
failing) or runs out of time (node); Gauss-Newton (dynamics curvature
dropped) matches exact on the nominal model but cycles on the network.
No rclpy here.
"""

from nnmpc_controller.controllers.nmpc.config import HESSIANS, NODE_BACKENDS, SUCCESS_STATUSES, NMPCConfig
from nnmpc_controller.controllers.nmpc.factories import make_nmpc_node, make_nmpc_nominal
from nnmpc_controller.controllers.nmpc.solver import NonlinearMPC
from nnmpc_controller.controllers.nmpc.symbolic import (
    SymbolicDynamics,
    casadi_neural_dynamics,
    casadi_physics_dynamics,
    rk4_function,
)
from nnmpc_controller.controllers.nmpc.tick_map import NeuralTickMap

_rk4_function = rk4_function  # the name before the split into a package

__all__ = [
    "HESSIANS",
    "NODE_BACKENDS",
    "SUCCESS_STATUSES",
    "NMPCConfig",
    "NeuralTickMap",
    "NonlinearMPC",
    "SymbolicDynamics",
    "casadi_neural_dynamics",
    "casadi_physics_dynamics",
    "make_nmpc_node",
    "make_nmpc_nominal",
    "rk4_function",
]
