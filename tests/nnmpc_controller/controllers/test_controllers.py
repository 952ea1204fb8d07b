"""The geometric baseline: exact hover, saturation-safe allocation, closed-loop tracking."""

from __future__ import annotations

import numpy as np
import pytest

from nnmpc_controller.analysis.harness import fly_closed_loop, horizon_from_trajectory
from nnmpc_controller.analysis.metrics import tracking_rmse
from nnmpc_controller.controllers import (
    CONTROLLERS,
    GeometricController,
    GeometricGains,
    UnknownControllerError,
    guard_command,
    make_controller,
)
from quad_common import QuadParams, hover_state, mix
from traj_gen import make_trajectory

P = QuadParams()


def test_at_the_reference_it_commands_exact_hover():
    ctrl = make_controller("geometric", P)
    ref = horizon_from_trajectory(make_trajectory("hover"), 0.0, 21, 0.1)
    out = ctrl.compute(hover_state((0, 0, 3)), ref)
    np.testing.assert_allclose(out.u, np.full(4, P.hover_input), atol=1e-12)


def test_allocation_respects_limits_and_keeps_thrust():
    ctrl = GeometricController(P.aero_off)
    rng = np.random.default_rng(0)
    for _ in range(500):
        thrust = rng.uniform(0, 40)
        torque = rng.normal(0, 3, 3)
        u, _ = ctrl._allocate(thrust, torque)
        assert np.all(u >= P.u_min) and np.all(u <= P.u_max)
        wrench = mix(u, P)
        if 4 * P.u_min < thrust < 4 * P.u_max:
            assert wrench[0] == pytest.approx(thrust, rel=1e-9)  # collective thrust is never traded away


def test_unsaturated_allocation_is_the_exact_inverse_mixer():
    ctrl = GeometricController(P.aero_off)
    u, yaw_scale = ctrl._allocate(20.0, np.array([0.1, -0.2, 0.05]))
    np.testing.assert_allclose(mix(u, P), [20.0, 0.1, -0.2, 0.05], atol=1e-12)
    assert yaw_scale == 1.0


def test_guard_never_passes_nan_or_out_of_limit():
    u, why = guard_command(np.array([np.nan, 1, 2, 3]), P)
    assert why == "non-finite" and np.allclose(u, P.hover_input)
    u, why = guard_command(np.array([-1.0, 10.0, 2.0, 3.0]), P)
    assert why == "clipped" and u.tolist() == [0.0, 9.0, 2.0, 3.0]
    u, why = guard_command(np.array([1.0, 2.0, 3.0]), P)
    assert why == "non-finite"


def test_unknown_controller_is_named():
    with pytest.raises(UnknownControllerError, match="'nope'"):
        make_controller("nope", P)
    assert "geometric" in CONTROLLERS


def test_hover_holds_from_a_perturbed_start():
    log = fly_closed_loop(
        make_controller("geometric", P),
        make_trajectory("hover"),
        20.0,
        P,
        initial_state=hover_state((0.5, -0.5, 2.5), yaw=0.3),
    )
    assert np.linalg.norm(log.states[-1, 0:3] - [0, 0, 3]) < 0.02
    assert abs(log.states[-1, 5]) < 0.02


def test_rd1_tracking_with_aerodynamics_on():
    """Bound from the design: the baseline ignores drag, A_k/m (v + v|v|) = 0.54 m/s^2 at the
    circle's 1.88 m/s, and its position stiffness is pos_wn^2 = 1.96 1/s^2: a steady lag of
    0.28 m that the integrator cannot remove because the drag direction turns with the circle.
    So in steady state (after 15 s) the RMSE lies in [0.2, 0.35] m (25 % margin for the 10 Hz
    attitude loop), and without aerodynamics, where the nominal model is exact, below 0.05 m
    once the integral of the climb has unwound (after 20 s)."""
    assert GeometricGains().pos_wn ** 2 == pytest.approx(1.96)
    log = fly_closed_loop(make_controller("geometric", P), make_trajectory("rd1"), 30.0, P)
    assert 0.2 < tracking_rmse(log, after=15.0) < 0.35
    assert tracking_rmse(log, after=5.0) < 0.35  # the 1 m climb at the start is over by 5 s
    log_vac = fly_closed_loop(make_controller("geometric", P), make_trajectory("rd1"), 30.0, P.aero_off)
    assert tracking_rmse(log_vac, after=20.0) < 0.05  # once the integrator has unwound
    assert np.all(np.isfinite(log.commands)) and np.all((log.commands >= 0) & (log.commands <= 9))
