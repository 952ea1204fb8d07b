"""QuadParams for any 4-rotor vehicle and the one loop rate, against exact answers."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from quad_common import QuadParams, load_vehicle, mixer_matrix, state_derivative
from quad_common.errors import InvalidParameterError
from quad_common.params import DT_INTERNAL_S, check_rate

# --- the loop rate ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("rate", [1.0, 10.0, 20.0, 25.0, 50.0, 100.0, 125.0, 200.0, 250.0, 500.0, 1000.0])
def test_rates_that_divide_the_integration_step_give_their_tick(rate):
    assert check_rate(rate) == 1.0 / rate
    steps = (1.0 / rate) / DT_INTERNAL_S
    assert steps == pytest.approx(round(steps), abs=1e-9)


@pytest.mark.parametrize(
    ("rate", "why"),
    [
        (400.0, "not a whole number of the plant's integration step"),  # 2.5 ms of 1 ms steps
        (30.0, "ns, not a whole number"),  # 33333333.33 ns
        (0.5, "[1, 1000]"),
        (2000.0, "[1, 1000]"),
        (math.nan, "finite"),
        (True, "finite number"),
    ],
)
def test_a_rate_the_loop_cannot_keep_is_refused_by_name(rate, why):
    with pytest.raises(InvalidParameterError) as info:
        check_rate(rate)
    assert info.value.name == "rate_hz" and why in str(info.value)


def test_the_rate_is_judged_against_the_given_step():
    assert check_rate(400.0, dt_internal=0.0005) == 1.0 / 400.0
    with pytest.raises(InvalidParameterError):
        check_rate(100.0, dt_internal=0.003)


# --- any vehicle ----------------------------------------------------------------------------------------------------


def test_the_paper_vehicle_keeps_its_own_equations():
    p = QuadParams()
    assert p.mixer is None and p.diagonal_inertia and p.vehicle == "paper"
    assert p.hover_u == (4.905,) * 4 and p.thrust_range == (0.0, 36.0)
    np.testing.assert_array_equal(
        mixer_matrix(p), [[1, 1, 1, 1], [0, -0.25, 0, 0.25], [-0.25, 0, 0.25, 0], [-0.2, 0.2, -0.2, 0.2]]
    )


def test_an_explicit_mixer_equal_to_the_paper_s_gives_the_same_derivative():
    paper = QuadParams()
    rows = mixer_matrix(paper).tolist()
    explicit = replace(paper, mixer=tuple(tuple(r) for r in rows))
    rng = np.random.default_rng(3)
    s = rng.normal(0.0, 0.5, (50, 12))
    u = rng.uniform(0.0, 9.0, (50, 4))
    np.testing.assert_allclose(state_derivative(s, u, explicit), state_derivative(s, u, paper), rtol=0, atol=1e-13)


def test_full_inertia_gives_the_euler_equations():
    p = replace(QuadParams(A_k=0.0), Ixy=0.05, Ixz=-0.02, Iyz=0.03)
    inertia = p.inertia_matrix()
    omega = np.array([0.4, -0.7, 0.9])
    u = np.array([4.0, 5.5, 4.2, 5.1])
    s = np.zeros(12)
    s[9:12] = omega
    tau = mixer_matrix(p)[1:] @ u
    expected = np.linalg.solve(inertia, tau - np.cross(omega, inertia @ omega))
    np.testing.assert_allclose(state_derivative(s, u, p)[9:12], expected, rtol=1e-12, atol=1e-14)
    # ... and numpy arrays of states (the batch path) agree with the single-state path
    np.testing.assert_allclose(state_derivative(np.stack([s, s]), u, p)[1], state_derivative(s, u, p), rtol=1e-14)


def test_an_indefinite_inertia_or_a_singular_mixer_is_refused():
    with pytest.raises(InvalidParameterError) as info:
        replace(QuadParams(), Ixy=2.0)  # 1.2 and 1.2 on the diagonal: eigenvalue -0.8
    assert info.value.name == "Ixx"
    singular = ((1.0, 1.0, 1.0, 1.0), (0.0, 0.0, 0.0, 0.0), (-0.25, 0.0, 0.25, 0.0), (-0.2, 0.2, -0.2, 0.2))
    with pytest.raises(InvalidParameterError) as info:
        replace(QuadParams(), mixer=singular)
    assert info.value.name == "mixer"


def test_hover_of_an_x_layout_vehicle_is_a_quarter_of_its_weight_per_rotor():
    p = load_vehicle("hummingbird").to_quad_params()
    assert p.input_quantity == "thrust" and p.mixer is not None
    np.testing.assert_allclose(p.hover_u, 0.5 * 9.81 / 4.0, rtol=1e-14)
    np.testing.assert_allclose(mixer_matrix(p) @ np.array(p.hover_u), [0.5 * 9.81, 0.0, 0.0, 0.0], atol=1e-15)
    assert p.thrust_range == pytest.approx((0.0, 4 * 5.57e-06 * 1500.0**2), rel=1e-14)


@pytest.mark.parametrize(("dt", "steps"), [(0.1, 20), (0.05, 20), (0.025, 20), (0.02, 25), (0.01, 50), (0.004, 125)])
def test_the_reference_covers_the_controllers_horizon_at_every_rate(dt, steps):
    from quad_common.params import VEHICLE_HORIZON_S, reference_steps

    assert reference_steps(dt) == steps
    assert reference_steps(dt) * dt >= min(VEHICLE_HORIZON_S, 20 * dt) - 1e-12
