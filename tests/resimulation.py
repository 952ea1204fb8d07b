"""Re-simulate a recorded flight tick by tick: how far the recorded transitions are from a model's."""

from __future__ import annotations

import numpy as np

from nnmpc_controller.flight import Flight
from quad_common.params import QuadParams
from quad_sim.simulator import Simulator

__all__ = ["worst_transition_error"]


def worst_transition_error(flight: Flight, params: QuadParams, dt: float = 0.1) -> float:
    """Largest |x_{k+1} - step(x_k, u_k)| over the flight, from each recorded state with its recorded command."""
    return max(
        float(
            np.abs(Simulator(params, state=flight.states[k]).step(flight.commands[k], dt) - flight.states[k + 1]).max()
        )
        for k in range(len(flight.t) - 1)
    )
