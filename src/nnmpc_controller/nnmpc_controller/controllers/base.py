"""What every controller provides, and the output guard every command passes.

A controller maps (state, reference horizon) to the four rotor inputs once
per tick. Controllers are chosen by name from :data:`CONTROLLERS` (see
``controllers/__init__.py``). No rclpy here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from quad_common import Horizon, QuadParams

__all__ = ["ControlOutput", "Controller", "dither", "guard_command"]


@dataclass(frozen=True)
class ControlOutput:
    """One tick's decision.

    Attributes:
        u: rotor inputs in the vehicle's input quantity (``params.input_quantity``: omega_i^2 for the
            paper's, rotor thrust in N for a rotor-speed vehicle), shape (4,), before the guard.
        info: scalar diagnostics (name -> value), published as key/values.
        predicted_positions: (n, 3) predicted path, when the controller has one.
        status: the optimiser's status by name this tick ("" for controllers without one).
    """

    u: NDArray[np.float64]
    info: dict[str, float] = field(default_factory=dict)
    predicted_positions: NDArray[np.float64] | None = None
    status: str = ""


class Controller(Protocol):
    """A tick-driven controller. ``compute`` must not raise on finite input.

    A controller may also offer ``prepare()``: the next tick's work that needs no measurement (the
    cascade's ``linearisation = "rti"``). The node calls it after sending each command, while the plant
    moves; ``compute`` does that work itself when it was not called, so the commands do not depend on it.
    Its ``prepares`` says whether ``prepare()`` has work to do (the harness times only those).
    """

    name: str

    def reset(self) -> None:
        """Forget internal state (integrators, warm starts)."""

    def compute(self, state: NDArray[np.float64], reference: Horizon) -> ControlOutput:
        """Rotor inputs for this tick from the 12-state and the reference horizon."""
        ...


def guard_command(u: NDArray[np.float64], params: QuadParams) -> tuple[NDArray[np.float64], str]:
    """The last line before publishing: finite and within [u_min, u_max], else the vehicle's hover input (``hover_u``).

    Returns the command and "" if it passed untouched, or a word saying what was done.
    """
    u = np.asarray(u, dtype=float).reshape(-1)
    if u.shape != (4,) or not np.all(np.isfinite(u)):
        return np.array(params.hover_u, dtype=float), "non-finite"
    clipped = np.clip(u, params.u_min, params.u_max)
    return clipped, ("clipped" if np.any(clipped != u) else "")


def dither(u: NDArray[np.float64], std: float, seed: int, tick: int) -> NDArray[np.float64]:
    """``u`` plus seeded Gaussian input dither for data collection (before the guard).

    The noise of tick ``tick`` depends only on (seed, tick), so a lockstep
    graph flight and the in-process loop dither identically, whatever the
    message timing. ``std = 0`` returns ``u`` unchanged.
    """
    u = np.asarray(u, dtype=float)
    if std == 0.0:
        return u
    return u + std * np.random.default_rng([int(seed), int(tick)]).standard_normal(u.shape)
