"""Tick-mean inputs through the motor lag: exact against RotorPy's own motor model, and the closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nnmpc_controller.flight import Flight
from nnmpc_controller.learning.motor_lag import lag_applies, lagged_flight, tick_mean_inputs
from quad_common import hover_state, load_vehicle
from quad_common.errors import ConfigError
from quad_sim.rotorpy_plant import RotorPyConfig
from quad_sim.simulator import SimConfig, make_plant

DT = 0.01


def test_rotorpy_s_lagged_rotors_give_exactly_the_tick_mean_thrust() -> None:
    """Equal commands on the four rotors, aerodynamics off: level flight, so each tick's change of v_z is
    (sum of the mean thrusts / m - g) dt. With the tick-mean inputs this holds to the integrator's tolerance;
    with the raw commands it is off by the lag."""
    vehicle = load_vehicle("hummingbird")
    params = vehicle.to_quad_params()
    start = hover_state((0.0, 0.0, 5.0))
    plant = make_plant(
        "rotorpy",
        "hummingbird",
        params,
        SimConfig(ground=False),
        start,
        RotorPyConfig(aero=False, rtol=1e-10, atol=1e-12),
    )
    rng = np.random.default_rng(3)
    per_rotor = params.hover_input * rng.uniform(0.6, 1.4, 60)
    commands = np.repeat(per_rotor[:, None], 4, axis=1)
    vz = [plant.state[8]]
    for u in commands:
        plant.step(u, DT)
        vz.append(plant.state[8])
    thrust = (np.diff(vz) / DT + params.g) * params.m  # the mean total thrust of each tick
    # the plant starts its rotors at hover: a hover tick first starts the lag there
    t = np.arange(len(commands) + 1) * DT
    mean = tick_mean_inputs(t, np.vstack([np.full(4, params.hover_input), commands]), 0.005)[1:]
    assert np.abs(mean.sum(1) - thrust).max() < 1e-6 * thrust.max()
    assert np.abs(commands.sum(1) - thrust).max() > 0.1 * np.abs(np.diff(commands.sum(1))).max()
    assert vehicle.motor_time_constant == 0.005


def test_a_held_command_is_itself_and_a_step_follows_the_closed_form() -> None:
    """Thrust and omega^2 inputs alike: sqrt(u) is the rotor speed up to a scale, which cancels."""
    tau, n = 0.005, 6
    t = np.arange(n) * DT
    held = np.full((n, 4), 4.0)
    assert np.allclose(tick_mean_inputs(t, held, tau), held, rtol=1e-14)
    step = held.copy()
    step[3:] = 9.0
    out = tick_mean_inputs(t, step, tau)
    r0, r1 = 2.0, 3.0  # rotor speeds (up to a scale)
    e = r0 - r1
    a1 = tau * (1 - math.exp(-DT / tau)) / DT
    a2 = tau * (1 - math.exp(-2 * DT / tau)) / (2 * DT)
    first = r1**2 + 2 * r1 * e * a1 + e * e * a2  # the mean of omega^2 over the step's tick
    assert out[3, 0] == pytest.approx(first, rel=1e-12)
    assert 4.0 < out[3, 0] < 9.0 and out[4, 0] == pytest.approx(9.0, rel=0.1) and out[4, 0] < 9.0
    assert np.array_equal(tick_mean_inputs(t, step, 0.0), step)


def test_a_missing_command_restarts_the_lag_and_bad_input_is_refused() -> None:
    u = np.array([[4.0] * 4, [np.nan] * 4, [9.0] * 4, [9.0] * 4])
    out = tick_mean_inputs(np.arange(4) * DT, u, 0.005)
    assert np.isnan(out[1]).all() and np.allclose(out[2:], 9.0)
    with pytest.raises(ConfigError, match="motor time constant -1"):
        tick_mean_inputs(np.arange(4) * DT, u, -1.0)
    with pytest.raises(ConfigError, match="must be"):
        tick_mean_inputs(np.arange(3) * DT, u, 0.005)


def test_only_a_rotorpy_flight_of_a_lagged_vehicle_is_changed() -> None:
    t = np.arange(4) * DT
    u = np.array([[4.0] * 4, [9.0] * 4, [9.0] * 4, [4.0] * 4])
    builtin = Flight(t, np.zeros((4, 12)), u, meta={"plant": "builtin"})
    rotorpy = Flight(t, np.zeros((4, 12)), u, meta={"plant": "rotorpy"})
    assert not lag_applies(builtin, 0.005) and not lag_applies(rotorpy, 0.0) and lag_applies(rotorpy, 0.005)
    assert lagged_flight(builtin, 0.005) is builtin
    changed = lagged_flight(rotorpy, 0.005)
    assert np.array_equal(changed.states, rotorpy.states) and not np.allclose(changed.commands, u)
