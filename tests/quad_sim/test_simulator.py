"""The simulator around the one dynamics function: the ground plane, blow-ups as errors, seeded noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quad_common import QuadParams, hover_state
from quad_sim import SimConfig, Simulator

P = QuadParams()


def test_free_fall_without_aero_follows_parabola_until_ground():
    params = P.aero_off
    z0 = 5.0
    sim = Simulator(params, state=hover_state((0, 0, z0)))
    t_ground = math.sqrt(2 * z0 / params.g)
    t = 0.0
    while t + 0.1 < t_ground:
        sim.step(np.zeros(4), 0.1)
        t += 0.1
        assert sim.state[2] == pytest.approx(z0 - 0.5 * params.g * t * t, abs=1e-9)
        assert sim.state[8] == pytest.approx(-params.g * t, abs=1e-9)
    for _ in range(10):
        sim.step(np.zeros(4), 0.1)
    assert sim.state[2] == 0.0 and sim.state[8] == 0.0  # resting on the ground, not sinking


def test_a_blown_up_state_is_an_error_not_odometry():
    from quad_sim import SimulationError

    sim = Simulator(P, state=hover_state((0, 0, 5)))
    sim.state[6] = 1e200  # drag of v|v| overflows
    with np.errstate(all="ignore"), pytest.raises(SimulationError, match="non-finite"):
        sim.step(np.full(4, P.hover_input), 0.1)


def test_simulator_noise_is_seeded_and_off_by_default():
    s = hover_state((0, 0, 3))
    assert np.array_equal(Simulator(P, state=s).measure(), s)
    cfg = SimConfig(noise_std_position=0.1, disturbance_std_linear=0.5, seed=7)
    a, b = Simulator(P, cfg, state=s), Simulator(P, cfg, state=s)
    for _ in range(5):
        a.step(np.full(4, 4.905), 0.1)
        b.step(np.full(4, 4.905), 0.1)
    assert np.array_equal(a.measure(), b.measure())
    assert not np.allclose(a.state, s, atol=1e-6)  # the disturbance did act
