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


@pytest.mark.parametrize("vehicle", ["paper", "hummingbird"])
def test_the_float_loop_is_bit_for_bit_the_numpy_rk4_with_disturbance_and_ground(vehicle):
    """Simulator.step runs RK4 on Python floats (rk4_step_floats): the same result as numpy's rk4_step, to the bit."""
    from quad_common import rk4_step
    from quad_common.vehicle import load_vehicle

    params = QuadParams() if vehicle == "paper" else load_vehicle(vehicle).to_quad_params()
    rng = np.random.default_rng(11)
    cfg = SimConfig(disturbance_std_linear=0.5, disturbance_std_angular=0.2, seed=3)
    for trial in range(6):
        start = np.concatenate([rng.normal(0, 1, 3), rng.normal(0, 0.3, 3), rng.normal(0, 1, 6)])
        start[2] = 0.02 if trial % 2 else 2.0  # every other one touches the ground within the tick
        u = np.array(params.hover_u) * rng.uniform(0.3, 1.4, 4)
        sim = Simulator(params, cfg, state=start.copy())
        twin = Simulator(params, cfg, state=start.copy())  # the same seed: the same disturbance draw
        got = sim.step(u, 0.1)
        u_held = np.clip(u, params.u_min, params.u_max)
        d = twin._draw_disturbance()
        want = start.copy()
        for _ in range(100):
            want = twin._ground_contact(rk4_step(want, u_held, 0.001, params, d), u_held)
        assert np.array_equal(got, want), (trial, np.abs(got - want).max())


@pytest.mark.parametrize("vehicle", ["paper", "hummingbird", "crazyflie", "b-equals-Izz"])
def test_a_tick_in_the_air_is_compiled_and_one_that_touches_the_ground_is_flown_on_floats(vehicle, monkeypatch):
    """Simulator.step takes CasADi's compiled loop (quad_common.symbolic) where the tick stays in the air and
    finite, and the float loop otherwise; either way its result has the float loop's bits."""
    from quad_common.vehicle import load_vehicle

    if vehicle == "b-equals-Izz":  # constants that CasADi's simplification on the fly would have folded
        params = QuadParams(b=2.3)
    else:
        params = QuadParams() if vehicle == "paper" else load_vehicle(vehicle).to_quad_params()
    cfg = SimConfig(disturbance_std_linear=0.5, disturbance_std_angular=0.2, seed=5)
    calls: list[int] = []
    floats = Simulator._integrate_floats

    def counted(self, *args):
        calls.append(1)
        return floats(self, *args)

    monkeypatch.setattr(Simulator, "_integrate_floats", counted)
    rng = np.random.default_rng(17)
    for trial in range(30):
        start = np.concatenate([rng.normal(0, 1, 3), rng.normal(0, 0.3, 3), rng.normal(0, 1, 6)])
        on_ground = trial % 3 == 0
        start[2], start[8] = (0.02, -1.0) if on_ground else (5.0, 0.0)  # sinking onto the ground within 0.1 s
        u = np.array(params.hover_u) * rng.uniform(0.3, 1.4, 4)
        sim, twin = Simulator(params, cfg, state=start.copy()), Simulator(params, cfg, state=start.copy())
        calls.clear()
        got = sim.step(u, 0.1)
        assert calls == ([1] if on_ground else []), trial
        u_held = np.clip(u, params.u_min, params.u_max)
        want = floats(twin, start.copy(), u_held, 0.001, 100, twin._draw_disturbance())
        assert np.array_equal(got.view(np.uint64), want.view(np.uint64)), (trial, np.abs(got - want).max())


def test_a_replaced_parameter_set_is_stepped_with_its_own_compiled_loop():
    """The simulator keeps the compiled loop it last used, by the parameters' identity: replaced parameters (as
    the node's parameter callback replaces them) are stepped with theirs, the float loop's bits for them."""
    from dataclasses import replace

    start = hover_state((0, 0, 5)) + np.array([0, 0, 0, 0.1, -0.05, 0.2, 1.0, -0.5, 0.3, 0.2, -0.1, 0.1])
    sim = Simulator(P, state=start.copy())
    u = np.full(4, P.hover_input)
    sim.step(u, 0.1)
    sim.params = replace(P, A_k=0.05)
    before = sim.state.copy()
    got = sim.step(u, 0.1)
    want = Simulator(sim.params, state=before)._integrate_floats(before, u, 0.001, 100, None)
    assert np.array_equal(got.view(np.uint64), want.view(np.uint64))
    old = Simulator(P, state=before)._integrate_floats(before, u, 0.001, 100, None)
    assert not np.array_equal(got, old)  # the drag did change
