"""The geometric baseline: exact hover, saturation-safe allocation, closed-loop tracking; on any vehicle."""

from __future__ import annotations

import dataclasses
import math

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
from nnmpc_controller.controllers.fallback import FallbackLadder
from nnmpc_controller.controllers.geometric import THRUST_SHARE_FOR_TILT, TILT_BOUNDS_RAD
from quad_common import QuadParams, Vehicle, hover_state, load_vehicle, mix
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


# --- any vehicle ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dt", [0.1, 0.05, 0.02])
def test_the_paper_keeps_its_gains_at_any_rate(dt: float):
    assert GeometricGains.for_vehicle(P, dt) == GeometricGains(dt=dt)
    assert GeometricController(P).gains == GeometricGains()


@pytest.mark.parametrize("dt", [0.02, 0.01])
def test_another_vehicle_gets_loops_set_by_its_tick(hummingbird: QuadParams, dt: float):
    gains = GeometricGains.for_vehicle(hummingbird, dt)
    assert gains.att_wn == pytest.approx(0.2 / dt, rel=1e-15)  # 0.2 rad per tick: 20 rad/s at 100 Hz
    assert gains.pos_wn == pytest.approx(0.2 / dt / 6.0, rel=1e-15)  # six times slower than the attitude loop
    assert (gains.att_zeta, gains.pos_zeta, gains.dt) == (0.85, 0.9, dt)
    assert gains.pos_ki / gains.pos_wn**3 == pytest.approx(0.4 / 1.4**3, rel=1e-12)  # the paper's pole pattern
    assert gains.pos_ki * gains.integral_limit == pytest.approx(0.8, rel=1e-15)  # the paper's integral authority
    # 4.905 N of weight against 0.8 * 50.13 N: acos(0.1223) = 83 degrees, held at the upper bound of 60.
    assert gains.max_tilt_rad == TILT_BOUNDS_RAD[1]


def test_the_tilt_limit_comes_from_the_thrust():
    crazyflie = load_vehicle("crazyflie").to_quad_params()  # 0.294 N of weight, 0.575 N of thrust
    expected = math.acos(0.03 * 9.81 / (THRUST_SHARE_FOR_TILT * 4 * 2.3e-08 * 2500.0**2))
    assert math.degrees(expected) == pytest.approx(50.3, abs=0.1)
    assert GeometricGains.for_vehicle(crazyflie, 0.01).max_tilt_rad == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("dt", [0.02, 0.01])
def test_hover_at_the_reference_is_exactly_the_vehicles_hover_input(hummingbird: QuadParams, dt: float, offset):
    ref = horizon_from_trajectory(make_trajectory("hover"), 0.0, 21, dt)
    for params in (hummingbird, offset.to_quad_params()):
        out = make_controller("geometric", params, dt).compute(hover_state((0, 0, 3)), ref)
        np.testing.assert_allclose(out.u, params.hover_u, rtol=0.0, atol=1e-12)


def test_allocation_on_a_mixer_vehicle_gives_roll_and_pitch_priority_over_the_collective(hummingbird: QuadParams):
    """Within the limits always; the collective exact when everything fits; else the roll/pitch moments exact at
    the collective closest to the wanted one (one more step towards it would leave the limits)."""
    ctrl = GeometricController(hummingbird)
    assert ctrl.gains.attitude_priority
    low, high = hummingbird.thrust_range
    per_newton = np.linalg.inv(hummingbird.mixer_array())[:, 0]
    rng = np.random.default_rng(1)
    moved = 0
    for _ in range(500):
        thrust, torque = rng.uniform(-5, 60), rng.normal(0, 0.3, 3)
        u, _ = ctrl._allocate(thrust, torque)
        assert np.all(u >= hummingbird.u_min - 1e-12) and np.all(u <= hummingbird.u_max + 1e-12)
        wrench, wanted = mix(u, hummingbird), min(max(thrust, low), high)
        if wrench[0] == pytest.approx(wanted, rel=1e-9, abs=1e-12):
            continue
        if np.allclose(wrench[1:3], torque[0:2], rtol=1e-9, atol=1e-12):
            moved += 1
            step = 1e-6 * np.sign(wanted - wrench[0]) * per_newton
            nudged = u + step
            assert np.any(nudged < hummingbird.u_min) or np.any(nudged > hummingbird.u_max)
    assert moved > 0  # the case happens in this sample


def test_products_of_inertia_enter_the_attitude_law(hummingbird: QuadParams):
    """Level at the reference, spinning at omega: the torque is -I K_w omega + omega x I omega with the full I."""
    params = dataclasses.replace(hummingbird, Ixy=1e-4, Ixz=-2e-4, Iyz=3e-4)
    ctrl = make_controller("geometric", params, 0.01)
    omega = np.array([0.3, -0.2, 0.1])
    state = hover_state((0, 0, 3))
    state[9:12] = omega
    out = ctrl.compute(state, horizon_from_trajectory(make_trajectory("hover"), 0.0, 21, 0.01))
    inertia, gains = params.inertia_matrix(), ctrl.gains
    torque = -inertia @ (2 * gains.att_zeta * gains.att_wn * omega) + np.cross(omega, inertia @ omega)
    np.testing.assert_allclose(mix(out.u, params), [params.m * params.g, *torque], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("dt", [0.02, 0.01])
def test_recovers_from_a_1_m_start_below_and_tracks_on_the_hummingbird(hummingbird: QuadParams, dt: float):
    """Every flight of the launcher starts 1 m below at rest: a full-throttle climb that must not cost the
    attitude (roll/pitch get priority over the collective when the rotors saturate). Measured: 3 mm RMSE after
    5 s at 100 Hz, 79 mm at 50 Hz, on a 4 m/s circle."""
    trajectory = make_trajectory("circle", speed=4.0)
    log = fly_closed_loop(make_controller("geometric", hummingbird, dt), trajectory, 10.0, hummingbird, dt=dt)
    assert len(log.t) == round(10.0 / dt) and np.all(np.isfinite(log.states))
    assert tracking_rmse(log, after=5.0) < (0.12 if dt == 0.02 else 0.01)
    assert np.max(np.abs(log.states[:, 3:5])) < GeometricGains.for_vehicle(hummingbird, dt).max_tilt_rad + 0.2


@pytest.mark.parametrize("dt", [0.02, 0.01])
def test_tracks_a_2_m_s_circle_on_the_hummingbird(hummingbird: QuadParams, dt: float):
    """4 s from rest on the circle's start (1.5 s ramp to 2 m/s, 5 m radius), the builtin plant (the nominal model
    exactly): measured RMSE 6.4 mm at 50 Hz, 0.78 mm at 100 Hz (with the loops set per tick for robustness: the
    paper-shaped, three times faster loops gave 0.30 and 0.026 mm here but tumbled from a 1 m start below)."""
    trajectory = make_trajectory("circle", speed=2.0)
    log = fly_closed_loop(
        make_controller("geometric", hummingbird, dt),
        trajectory,
        4.0,
        hummingbird,
        dt=dt,
        initial_state=trajectory.start_state(drop=0.0),
    )
    assert len(log.t) == round(4.0 / dt) and np.all(np.isfinite(log.states))
    assert tracking_rmse(log) < (1e-2 if dt == 0.02 else 1.2e-3)


def test_guard_and_ladder_fall_back_to_each_rotors_hover_input(offset: Vehicle):
    params = offset.to_quad_params()
    hover = np.array(params.hover_u)
    assert hover[2] - hover[0] > 0.4  # uneven: a scalar hover would tip it over
    u, why = guard_command(np.array([np.nan, 1, 2, 3]), params)
    assert why == "non-finite" and np.array_equal(u, hover)
    ladder = FallbackLadder(params, 0.01)
    u, level = ladder.fail(np.full(12, np.nan))
    assert level == ladder.hover_level and np.array_equal(u, hover)
    u, _ = ladder.fail(hover_state((0, 0, 3)))  # hover-hold at rest, level: the vehicle's own hover
    np.testing.assert_allclose(u, hover, rtol=0.0, atol=1e-12)
    assert ladder._hold.gains == GeometricGains.for_vehicle(params, 0.01)
