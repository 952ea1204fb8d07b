"""Controllers by name: every controller of the project flies on the same harness.

``make_controller(name, params, dt, options)`` builds one; the node, ``nnmpc
fly --controller NAME`` and the benchmarks all go through it.

=============  ==============================================================
nnmpc          the product: the neural ODE linearised every tick, cascade QP on OSQP
mpc-oracle     the same MPC on the true model (the simulator's, aerodynamics on): the bound
nmpc-node      nonlinear MPC (CasADi + IPOPT) on the same neural ODE, no linearisation
nmpc-nominal   nonlinear MPC on the Newton-Euler model without aerodynamics ("traditional NMPC")
geometric      SE(3) geometric tracking on the nominal model
rotorpy-se3    RotorPy's own SE3Control (a controller no one here wrote), adapted
=============  ==============================================================

Every controller reads the vehicle (``QuadParams``: its mixer, inertia, hover
input and limits); ``rotorpy-se3`` also reads the vehicle file
(``ControllerOptions.vehicle``, None: the shipped one ``params.vehicle`` names).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from nnmpc_controller.controllers.base import Controller, ControlOutput, dither, guard_command
from nnmpc_controller.controllers.cascade_mpc import CascadeMPC, MPCConfig
from nnmpc_controller.controllers.fallback import FallbackLadder, braking_horizon, hold_position_horizon
from nnmpc_controller.controllers.geometric import GeometricController, GeometricGains
from nnmpc_controller.errors import UnknownControllerError
from quad_common import TICK_S, QuadParams
from quad_common.vehicle import DEFAULT_VEHICLE, Vehicle, load_vehicle

if TYPE_CHECKING:
    from nnmpc_controller.control.models import DynamicsModel

__all__ = [
    "CONTROLLERS",
    "CONTROLLER_SETTINGS",
    "DEFAULT_CONTROLLER",
    "ORACLE_BUDGET_MS",
    "CascadeMPC",
    "ControlOutput",
    "Controller",
    "ControllerOptions",
    "FallbackLadder",
    "GeometricController",
    "GeometricGains",
    "MPCConfig",
    "UnknownControllerError",
    "braking_horizon",
    "dither",
    "guard_command",
    "hold_position_horizon",
    "make_controller",
]


@dataclass(frozen=True)
class ControllerOptions:
    """What a controller may be told beyond the vehicle's ``QuadParams``: the model, the MPC settings, the vehicle file.

    ``model`` is a folder (``None``: the shipped model of ``vehicle``) or an already loaded
    :class:`~nnmpc_controller.control.models.DynamicsModel`. ``vehicle`` is the
    vehicle record (:func:`quad_common.vehicle.load_vehicle`) for a controller
    that needs more than ``QuadParams`` says (``rotorpy-se3``: RotorPy's
    parameter set); ``None`` loads the shipped vehicle ``params.vehicle`` names.
    """

    model: str | os.PathLike[str] | DynamicsModel | None = None
    mpc: MPCConfig | None = None  # None: the vehicle's defaults at the tick (MPCConfig.for_vehicle)
    vehicle: Vehicle | None = None  # the vehicle file's record (None: the paper's); a model must be trained on it
    plant: str = "builtin"  # the plant flown: mpc-oracle's model is its dynamics (builtin or rotorpy)


def _learned_model(options: ControllerOptions) -> DynamicsModel:
    model = options.model
    if model is None or isinstance(model, (str, os.PathLike)):
        from nnmpc_controller.learning.artifact import default_model_path, load_artifact

        vehicle = options.vehicle or load_vehicle(DEFAULT_VEHICLE)
        if model is None:  # the shipped model of this vehicle (this plant's first); refused if none learned it
            return load_artifact(default_model_path(vehicle, options.plant), vehicle=vehicle).model
        return load_artifact(Path(model), vehicle=vehicle).model
    return model


def _mpc_config(params: QuadParams, dt: float, options: ControllerOptions) -> MPCConfig:
    """The given MPC settings at tick ``dt``, or the vehicle's defaults (:meth:`MPCConfig.for_vehicle`)."""
    return MPCConfig.for_vehicle(params, dt) if options.mpc is None else replace(options.mpc, dt=dt)


def _nnmpc(params: QuadParams, dt: float, options: ControllerOptions) -> Controller:
    return CascadeMPC(_learned_model(options), params, _mpc_config(params, dt, options), name="nnmpc")


def _mpc_oracle(params: QuadParams, dt: float, options: ControllerOptions) -> Controller:
    """The cascade on the plant's own model: this project's equations, or RotorPy's (finite differences through it).

    RotorPy's ``statedot`` costs about 0.7 ms a call here: along the whole prediction (LTV, 50 points of 32
    perturbations) a tick took 1.1 s, so on RotorPy the oracle linearises about the current point only
    (``linearisation = "current"``, 32 calls, about 25 ms) and its time budget is lifted: it is a bound on
    accuracy, not a contender on speed.
    """
    config = _mpc_config(params, dt, options)
    if options.plant == "rotorpy":
        from nnmpc_controller.control.rotorpy_model import RotorPyModel

        vehicle = options.vehicle or load_vehicle(params.vehicle)
        model: DynamicsModel = RotorPyModel(vehicle, params)
        config = replace(config, time_budget_ms=ORACLE_BUDGET_MS, linearisation="current")
        return CascadeMPC(model, params, config, name="mpc-oracle")
    from nnmpc_controller.control.models import PhysicsModel

    return CascadeMPC(PhysicsModel(params), params, config, name="mpc-oracle")


def _nmpc_node(params: QuadParams, dt: float, options: ControllerOptions) -> Controller:
    from nnmpc_controller.controllers.nmpc import make_nmpc_node  # CasADi is imported only when asked for
    from nnmpc_controller.learning.neural_ode import NeuralModel

    model = _learned_model(options)
    if not isinstance(model, NeuralModel):
        raise TypeError(f"nmpc-node needs a neural ODE model (NeuralModel), got {type(model).__name__}")
    return make_nmpc_node(params, dt, model)


def _nmpc_nominal(params: QuadParams, dt: float, options: ControllerOptions) -> Controller:
    from nnmpc_controller.controllers.nmpc import make_nmpc_nominal

    return make_nmpc_nominal(params, dt)


def _geometric(params: QuadParams, dt: float, options: ControllerOptions) -> Controller:
    return GeometricController(params.aero_off, GeometricGains.for_vehicle(params, dt))


def _rotorpy_se3(params: QuadParams, dt: float, options: ControllerOptions) -> Controller:
    from nnmpc_controller.controllers.rotorpy_se3 import RotorPySE3  # RotorPy (and torch) only when asked for

    return RotorPySE3(params, options.vehicle)


# name -> (factory, one-line description). The nominal model (no aerodynamics)
# is what a controller may know unless it learns more; the oracle is told the truth.
CONTROLLERS: dict[str, tuple[Callable[[QuadParams, float, ControllerOptions], Controller], str]] = {
    "nnmpc": (
        _nnmpc,
        "the NNMPC: neural ODE linearised every tick, cascade QP (position -> attitude -> rotors) on OSQP",
    ),
    "mpc-oracle": (_mpc_oracle, "the same cascade MPC on the true model (aerodynamics on): the bound"),
    "nmpc-node": (_nmpc_node, "nonlinear MPC (CasADi + IPOPT) on the same neural ODE, no linearisation"),
    "nmpc-nominal": (_nmpc_nominal, "nonlinear MPC (CasADi + IPOPT) on the Newton-Euler model without aerodynamics"),
    "geometric": (
        _geometric,
        "Lee et al. SE(3) geometric tracking with integral action on the nominal model (baseline)",
    ),
    "rotorpy-se3": (
        _rotorpy_se3,
        "RotorPy's own SE3Control (Lee et al., RotorPy's gains), adapted: a controller no one here wrote",
    ),
}

DEFAULT_CONTROLLER = "nnmpc"
ORACLE_BUDGET_MS = 1e5  # mpc-oracle's time budget on the RotorPy plant: no deadline for the bound

# What each controller of the registry reads beyond the vehicle and dt (above):
# the cascade MPCs read MPCConfig; only the NNMPC and the NMPC on the neural ODE load the model;
# the oracle flies the true physics, nmpc-nominal its own NMPCConfig, geometric its own gains,
# rotorpy-se3 RotorPy's gains from the vehicle file.
CONTROLLER_SETTINGS: dict[str, frozenset[str]] = {
    "nnmpc": frozenset({"mpc", "model_path"}),
    "mpc-oracle": frozenset({"mpc"}),
    "nmpc-node": frozenset({"model_path"}),
    "nmpc-nominal": frozenset(),
    "geometric": frozenset(),
    "rotorpy-se3": frozenset(),
}


def make_controller(
    name: str, params: QuadParams, dt: float = TICK_S, options: ControllerOptions | None = None
) -> Controller:
    """Build the controller ``name`` for a vehicle with ``params``, ticking every ``dt`` s."""
    if name not in CONTROLLERS:
        raise UnknownControllerError(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)}")
    return CONTROLLERS[name][0](params, dt, options or ControllerOptions())
