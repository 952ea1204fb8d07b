"""The compiled RK4 loop (quad_common.symbolic.compiled_rk4) against the loop on Python floats, to the bit."""

from __future__ import annotations

import time

import numpy as np
import pytest

from quad_common import QuadParams, rk4_step_floats
from quad_common.symbolic import compiled_rk4
from quad_common.vehicle import load_vehicle


def _vehicles() -> dict[str, QuadParams]:
    return {
        "paper": QuadParams(),
        "hummingbird": load_vehicle("hummingbird").to_quad_params(),
        "crazyflie": load_vehicle("crazyflie").to_quad_params(),
        "products-of-inertia": QuadParams(Ixy=0.05, Ixz=-0.03, Iyz=0.02),  # the full Euler equations
        # constants that coincide, where CasADi's simplification on the fly would rewrite (k x) / m as x, or
        # (b x) / Izz as x with the paper's Ixx == Iyy: last-bit differences, were it left on
        "k-equals-m": QuadParams(m=0.3, k=0.3, u_max=90.0),
        "b-equals-Izz": QuadParams(b=2.3),
    }


def _bits(values: object) -> np.ndarray:
    """The doubles' bit patterns: equal only if every value is, the sign of a zero included."""
    return np.asarray(values, dtype=np.float64).view(np.uint64)


@pytest.mark.parametrize("vehicle", list(_vehicles()))
@pytest.mark.parametrize(("h", "n_sub"), [(0.001, 100), (0.001, 10), (0.0025, 4)])
@pytest.mark.parametrize("disturbed", [False, True])
def test_every_compiled_step_is_the_float_loop_s_to_the_bit(vehicle, h, n_sub, disturbed):
    """Random states far from hover (tilted, spinning, fast: every drag and gyroscopic term at work), some with
    zeros and negative zeros, random inputs inside the limits (some zero): each of the n_sub states has the bits of
    rk4_step_floats's after as many steps."""
    params = _vehicles()[vehicle]
    rk4 = compiled_rk4(params, h, n_sub, disturbed)
    seed = list(_vehicles()).index(vehicle) * 100 + n_sub + 7 * disturbed  # the same states every run
    rng = np.random.default_rng(seed)
    for trial in range(40):
        x = np.concatenate([rng.normal(0, 3, 3), rng.normal(0, 0.6, 3), rng.normal(0, 3, 6)])
        if trial % 4 == 1:
            x[rng.random(12) < 0.5] = 0.0 if trial % 8 == 1 else -0.0
        u = np.clip(np.array(params.hover_u) * rng.uniform(0.0, 1.6, 4), params.u_min, params.u_max)
        if trial % 4 == 2:
            u[rng.random(4) < 0.5] = 0.0 if trial % 8 == 2 else -0.0
        d = rng.normal(0, 1, 6).tolist() if disturbed else None
        xs, us = x.tolist(), u.tolist()
        path = rk4.states(xs, us, d)
        assert path.shape == (12, n_sub)
        end, lowest = rk4.tick(xs, us, d)
        assert np.array_equal(_bits(end), _bits(path[:, -1])) and lowest == path[2].min()
        for j in range(n_sub):
            xs = rk4_step_floats(xs, us, h, params, d)
            assert np.array_equal(_bits(path[:, j]), _bits(xs)), (trial, j, np.abs(path[:, j] - np.array(xs)).max())


def test_casadi_s_simplification_is_left_as_it_was():
    """The build switches CasADi's simplification on the fly off for itself only: a user's graphs keep theirs."""
    import casadi as ca

    before = ca.GlobalOptions.getSimplificationOnTheFly()
    compiled_rk4(QuadParams(m=1.7), 0.001, 3, False)  # a new one: built now
    assert ca.GlobalOptions.getSimplificationOnTheFly() == before
    x = ca.SX.sym("x")
    assert str((2.0 * x) / 2.0) == ("x" if before else "((2*x)/2)")


def test_a_mixer_given_as_lists_is_compiled_too():
    """A QuadParams need not be hashable (a mixer of lists passes its checks): the cache keys on its values."""
    from dataclasses import replace

    hb = load_vehicle("hummingbird").to_quad_params()
    listed = replace(hb, mixer=[list(row) for row in hb.mixer])
    assert compiled_rk4(listed, 0.001, 100, False) is compiled_rk4(hb, 0.001, 100, False)
    x, u = [0.0, 0.0, 3.0, 0.1, -0.1, 0.2, 1.0, 0.5, -0.2, 0.3, -0.1, 0.2], list(hb.hover_u)
    y = list(x)
    for _ in range(100):
        y = rk4_step_floats(y, u, 0.001, listed)
    assert np.array_equal(_bits(compiled_rk4(listed, 0.001, 100, False).tick(x, u)[0]), _bits(y))


def test_it_is_built_once_per_arguments_and_refuses_what_it_was_not_built_for():
    params = QuadParams()
    assert compiled_rk4(params, 0.001, 100, False) is compiled_rk4(QuadParams(), 0.001, 100, False)
    assert compiled_rk4(params, 0.001, 100, False) is not compiled_rk4(params.aero_off, 0.001, 100, False)
    with pytest.raises(ValueError, match="without a disturbance"):
        compiled_rk4(params, 0.001, 100, False).states([0.0] * 12, [1.0] * 4, [0.0] * 6)
    with pytest.raises(ValueError, match="with a disturbance"):
        compiled_rk4(params, 0.001, 100, True).states([0.0] * 12, [1.0] * 4)
    for h, n_sub in ((0.0, 10), (float("nan"), 10), (0.001, 0)):
        with pytest.raises(ValueError, match="h > 0 and n_sub >= 1"):
            compiled_rk4(params, h, n_sub, False)


def test_a_blow_up_comes_out_non_finite_for_the_caller_to_see():
    """Where the float loop raises (or overflows), the compiled one returns NaN or inf: the simulator checks."""
    x = [0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 1e200, 0.0, 0.0, 0.0, 0.0, 0.0]
    with np.errstate(all="ignore"):
        path = compiled_rk4(QuadParams(), 0.001, 100, False).states(x, [4.905] * 4)
    assert not np.isfinite(path).all()


def test_the_compiled_tick_and_the_float_loop_timed_side_by_side():
    """The times printed, not asserted (no wall-clock assertion in a test); the end states asserted equal."""
    params, x, u = QuadParams(), [0.1, 0.2, 3.0, 0.05, -0.03, 0.3, 1.0, -0.5, 0.2, 0.1, -0.2, 0.05], [4.9] * 4
    rk4 = compiled_rk4(params, 0.001, 100, False)
    compiled, floats = [], []
    for _ in range(20):
        t0 = time.perf_counter()
        rk4.tick(x, u)
        t1 = time.perf_counter()
        y = list(x)
        for _ in range(100):
            y = rk4_step_floats(y, u, 0.001, params)
        t2 = time.perf_counter()
        compiled.append(t1 - t0)
        floats.append(t2 - t1)
    print(f"0.1 s tick: compiled {np.median(compiled) * 1e3:.3f} ms, floats {np.median(floats) * 1e3:.3f} ms")
    end, lowest = rk4.tick(x, u)
    assert np.array_equal(_bits(end), _bits(y)) and np.array_equal(_bits(end), _bits(rk4.states(x, u)[:, -1]))
    assert lowest == rk4.states(x, u)[2].min()
