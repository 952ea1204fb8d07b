"""The input a learned model sees on a plant with motor lag: each tick's command, as the rotors deliver it.

A 12-state model takes the rotor input as held over the tick. A plant with first-order motor dynamics
(RotorPy's: ``d omega / dt = (omega_cmd - omega) / tau_m``) does not deliver that: at 100 Hz with the
Hummingbird's ``tau_m`` = 5 ms, about 43 % of a step in the command arrives within the tick, the rest in the
next. The rotor speed is a state the model does not have, so the part of the response that depends on the
previous command cannot be learned from the 12-state and the command alone. On the Hummingbird's excitation
flights it is most of what the first learned model missed: regressed on ``u_k - u_{k-1}``, the one-step
angular-acceleration residual fell from 19.4 to 5.9 rad/s^2 rms, and the learned input matrix B was 10-30 %
weaker than the rigid body's, asymmetric across rotors (errors in variables: the dither the data carry for B
reaches the body late and attenuated).

:func:`tick_mean_inputs` replaces each recorded command by the **held command that gives the same mean thrust
over its tick**, through the vehicle file's ``motor_time_constant`` from the rotor speed the earlier commands
left: exact for the lag ODE with a command held over each tick (thrust ``k omega^2``). Training and
evaluation use these inputs for the neural and the nominal model alike; the controller still commands
``u`` (its model's input) and the plant lags it, as it does for ``mpc-oracle``, which knows RotorPy's
dynamics without the lag. No rclpy here.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from nnmpc_controller.flight import Flight
from quad_common.errors import ConfigError

__all__ = ["MOTOR_LAG_PLANTS", "lag_applies", "lagged_flight", "tick_mean_inputs"]

FloatArray = NDArray[np.float64]
MOTOR_LAG_PLANTS = frozenset({"rotorpy"})  # plants whose rotors lag the command (RotorPy's motor model, on by default)


def tick_mean_inputs(t: FloatArray, commands: FloatArray, tau_s: float) -> FloatArray:
    """Per tick, the command that, held with no lag, gives the mean thrust the lagged rotors give (K, 4).

    ``commands[k]`` is held over ``[t_k, t_{k+1})`` (the last tick over the one before's length). The rotors
    start each run of finite commands at its first command; a NaN command (none recorded) stays NaN and
    restarts the lag after it. ``tau_s`` 0 gives the commands back.

    Raises:
        ConfigError: a negative or non-finite ``tau_s``, or arrays whose shapes disagree.
    """
    if not (math.isfinite(tau_s) and tau_s >= 0.0):
        raise ConfigError(f"motor time constant {tau_s}: need a finite value >= 0 s", "motor_time_constant")
    u = np.asarray(commands, dtype=np.float64)
    times = np.asarray(t, dtype=np.float64)
    if u.ndim != 2 or times.shape != (len(u),):
        raise ConfigError(f"tick_mean_inputs: times {times.shape} and commands {u.shape} must be (K,) and (K, m)")
    if tau_s == 0.0 or len(u) < 2:
        return u.copy()
    h = np.diff(times)
    h = np.append(h, h[-1])
    decay = np.exp(-h / tau_s)
    a1 = tau_s * (1.0 - decay) / h  # mean of exp(-s / tau) over the tick
    a2 = tau_s * (1.0 - decay * decay) / (2.0 * h)  # mean of exp(-2 s / tau)
    # the stack's inputs are thrust [N] or omega^2 per rotor: sqrt(u) is the rotor speed up to a scale, which
    # cancels (the lag ODE is linear); the held command of equal mean thrust is the mean of its square
    target = np.sqrt(np.clip(u, 0.0, None))
    mean_sq = np.full_like(u, np.nan)
    speed = np.full(u.shape[1], np.nan)
    for k in range(len(u)):
        if not np.all(np.isfinite(target[k])):
            speed[:] = np.nan
            continue
        if not np.all(np.isfinite(speed)):
            speed = target[k].copy()
        gap = speed - target[k]  # omega(s) = target + gap exp(-s / tau) over the tick
        mean_sq[k] = target[k] ** 2 + 2.0 * target[k] * gap * a1[k] + gap * gap * a2[k]
        speed = target[k] + gap * decay[k]
    return mean_sq


def lag_applies(flight: Flight, tau_s: float) -> bool:
    """Whether ``flight``'s plant lagged its rotors: RotorPy's plant (its motor model on, the default) and a
    vehicle with a motor time constant. The builtin plant has no motor dynamics."""
    return flight.meta.get("plant", "builtin") in MOTOR_LAG_PLANTS and tau_s > 0.0


def lagged_flight(flight: Flight, tau_s: float) -> Flight:
    """``flight`` with its commands replaced by :func:`tick_mean_inputs` where the lag applies, else itself."""
    import dataclasses

    if not lag_applies(flight, tau_s):
        return flight
    return dataclasses.replace(flight, commands=tick_mean_inputs(flight.t, flight.commands, tau_s))
