"""Controllers by name: every controller of the project flies on the same harness.

``make_controller(name, params)`` builds one; the node, ``nnmpc fly
--controller NAME`` and the benchmarks all go through it.
"""

from __future__ import annotations

from typing import Callable

from quad_sim import QuadParams

from .base import ControlOutput, Controller, dither, guard_command
from .geometric import GeometricController, GeometricGains

__all__ = [
    "CONTROLLERS",
    "ControlOutput",
    "Controller",
    "GeometricController",
    "GeometricGains",
    "UnknownControllerError",
    "dither",
    "guard_command",
    "make_controller",
]


class UnknownControllerError(ValueError):
    """No controller of that name."""


# name -> (factory, one-line description). The nominal model (no aerodynamics)
# is what a controller may know unless it learns more.
CONTROLLERS: dict[str, tuple[Callable[[QuadParams, float], Controller], str]] = {
    "geometric": (
        lambda params, dt: GeometricController(params.aero_off, GeometricGains(dt=dt)),
        "Lee et al. SE(3) geometric tracking with integral action on the nominal model (baseline)",
    ),
}


def make_controller(name: str, params: QuadParams, dt: float = 0.1) -> Controller:
    """Build the controller ``name`` for a vehicle with ``params``, ticking every ``dt`` s."""
    if name not in CONTROLLERS:
        raise UnknownControllerError(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)}")
    return CONTROLLERS[name][0](params, dt)
