"""rotorpy-se3: RotorPy's own SE3Control behind our protocol, each mapping against an exact answer."""

from __future__ import annotations

import numpy as np
import pytest
from rotorpy.controllers.quadrotor_control import SE3Control
from rotorpy.vehicles.hummingbird_params import quad_params as ROTORPY_HUMMINGBIRD
from scipy.spatial.transform import Rotation

from nnmpc_controller.analysis.harness import fly_closed_loop, horizon_from_trajectory
from nnmpc_controller.analysis.metrics import tracking_rmse
from nnmpc_controller.controllers import CONTROLLER_SETTINGS, ControllerOptions, make_controller
from nnmpc_controller.controllers.rotorpy_se3 import RotorPySE3, flat_output, rotorpy_quad_params, rotorpy_state
from quad_common import Horizon, QuadParams, hover_state, rotation_matrix
from quad_common.errors import ConfigError, NnmpcError
from quad_common.vehicle import load_vehicle
from traj_gen import make_trajectory


def _random_state(rng: np.random.Generator) -> np.ndarray:
    return np.concatenate(
        [rng.uniform(-3, 3, 3), rng.uniform(-1.2, 1.2, 2), rng.uniform(-np.pi, np.pi, 1), rng.normal(0, 2, 6)]
    )


def _random_horizon(rng: np.random.Generator, dt: float, n: int = 21) -> Horizon:
    return Horizon(
        round(rng.uniform(0, 10) * 1e9),
        dt,
        rng.uniform(-3, 3, (n, 3)),
        rng.normal(0, 2, (n, 3)),
        rng.normal(0, 3, (n, 3)),
        rng.uniform(-3, 3, n),
    )


# --- the mappings ------------------------------------------------------------------------------------------------


def test_state_maps_to_rotorpys_dict_with_the_body_to_world_quaternion_scalar_last():
    rng = np.random.default_rng(1)
    for _ in range(200):
        s = _random_state(rng)
        d = rotorpy_state(s)
        assert np.array_equal(d["x"], s[0:3]) and np.array_equal(d["v"], s[6:9]) and np.array_equal(d["w"], s[9:12])
        # RotorPy reads q with scipy, scalar last, as body -> world: the same matrix as our ZYX eq. (3).
        np.testing.assert_allclose(Rotation.from_quat(d["q"]).as_matrix(), rotation_matrix(*s[3:6]), atol=1e-15)
        assert np.linalg.norm(d["q"]) == pytest.approx(1.0, abs=1e-15)
    level = rotorpy_state(hover_state((1, 2, 3), yaw=0.5))["q"]
    np.testing.assert_allclose(level, [0.0, 0.0, np.sin(0.25), np.cos(0.25)], atol=1e-16)  # a pure yaw about z


def test_a_state_of_the_wrong_shape_is_refused():
    with pytest.raises(ConfigError):
        rotorpy_state(np.zeros(13))


def test_flat_output_is_point_zero_with_forward_differences():
    dt, t = 0.01, 0.01 * np.arange(6)
    j, s = np.array([0.3, -0.2, 0.1]), np.array([1.0, 2.0, -0.5])
    acc = np.array([0.5, -1.0, 2.0]) + t[:, None] * j + 0.5 * t[:, None] ** 2 * s  # jerk j + s t, snap s
    yaw = 0.7 - 1.3 * t  # a constant yaw rate
    h = Horizon(0, dt, np.arange(18.0).reshape(6, 3), -np.arange(18.0).reshape(6, 3), acc, yaw)
    out = flat_output(h)
    assert np.array_equal(out["x"], h.position[0]) and np.array_equal(out["x_dot"], h.velocity[0])
    assert np.array_equal(out["x_ddot"], acc[0]) and out["yaw"] == 0.7
    np.testing.assert_array_equal(out["x_dddot"], (acc[1] - acc[0]) / dt)
    np.testing.assert_allclose(out["x_dddot"], j + 0.5 * dt * s, rtol=1e-9)  # forward difference, exactly
    np.testing.assert_allclose(out["x_ddddot"], s, rtol=1e-7)  # second difference of a quadratic: exact
    assert out["yaw_dot"] == pytest.approx(-1.3, rel=1e-12)


def test_flat_output_of_a_one_point_horizon_has_no_derivatives():
    h = Horizon(0, 0.0, np.ones((1, 3)), np.ones((1, 3)), np.ones((1, 3)), np.array([0.4]))
    out = flat_output(h)
    assert out["yaw_dot"] == 0.0 and not out["x_dddot"].any() and not out["x_ddddot"].any()


# --- the vehicle -------------------------------------------------------------------------------------------------


def test_quad_params_are_rotorpys_hummingbird():
    ours = rotorpy_quad_params(load_vehicle("hummingbird").to_quad_params())
    for key in ("mass", "Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz", "k_eta", "k_m", "kp_att", "kd_att", "tau_m"):
        assert ours[key] == pytest.approx(ROTORPY_HUMMINGBIRD[key], rel=1e-15), key
    assert ours["rotor_directions"].tolist() == ROTORPY_HUMMINGBIRD["rotor_directions"].tolist()
    for key, pos in ROTORPY_HUMMINGBIRD["rotor_pos"].items():
        np.testing.assert_allclose(ours["rotor_pos"][key], pos, rtol=1e-15)


def test_mass_and_inertia_are_the_stacks_overrides():
    params = load_vehicle("hummingbird").to_quad_params().with_overrides({"m": 0.6, "Izz": 0.008})
    ours = rotorpy_quad_params(params)
    assert (ours["mass"], ours["Izz"], ours["Ixx"]) == (0.6, 0.008, 0.00365)


def test_a_mixer_that_is_not_the_vehicles_is_refused():
    with pytest.raises(ConfigError, match="hummingbird"):
        rotorpy_quad_params(load_vehicle("hummingbird").to_quad_params(), load_vehicle("paper"))
    with pytest.raises(ConfigError):
        rotorpy_quad_params(QuadParams().with_overrides({"l": 0.3}))  # the paper with another arm
    with pytest.raises(NnmpcError):
        make_controller("rotorpy-se3", QuadParams(vehicle="nope"))  # no vehicle of that name ships


def test_se3control_never_reads_the_motor_time_constant():
    """Why ``motor_model=False`` is honest: the same update with tau_m = 0 and with RotorPy's 5 ms."""
    rng = np.random.default_rng(2)
    lagless = SE3Control({**ROTORPY_HUMMINGBIRD, "tau_m": 0.0})
    lagged = SE3Control(ROTORPY_HUMMINGBIRD)
    for _ in range(20):
        state, flat = rotorpy_state(_random_state(rng)), flat_output(_random_horizon(rng, 0.01))
        a, b = lagless.update(0.0, state, flat), lagged.update(0.0, state, flat)
        for key in a:
            assert np.array_equal(a[key], b[key]), key


# --- the controller ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dt", [0.02, 0.01])
def test_hover_at_the_reference_is_exactly_the_hover_input(hummingbird: QuadParams, dt: float):
    ctrl = make_controller("rotorpy-se3", hummingbird, dt)
    out = ctrl.compute(hover_state((0, 0, 3)), horizon_from_trajectory(make_trajectory("hover"), 0.0, 21, dt))
    np.testing.assert_allclose(out.u, hummingbird.hover_u, rtol=0.0, atol=1e-12)
    assert out.info["thrust_n"] == pytest.approx(hummingbird.m * hummingbird.g, rel=1e-15)


def test_uneven_hover_of_an_offset_centre_of_mass(offset):
    params = offset.to_quad_params()
    ctrl = make_controller("rotorpy-se3", params, 0.01, ControllerOptions(vehicle=offset))
    out = ctrl.compute(hover_state((0, 0, 3)), horizon_from_trajectory(make_trajectory("hover"), 0.0, 21, 0.01))
    np.testing.assert_allclose(out.u, params.hover_u, rtol=0.0, atol=1e-12)
    assert out.u[2] > out.u[0] + 0.4  # the rear rotors carry more


def test_command_is_se3control_on_rotorpys_own_parameters(hummingbird: QuadParams):
    """Independent: RotorPy's published Hummingbird dict, scipy's ZYX quaternion, a hand-made flat output."""
    rng = np.random.default_rng(3)
    ctrl = make_controller("rotorpy-se3", hummingbird, 0.01)
    theirs = SE3Control(ROTORPY_HUMMINGBIRD)
    for _ in range(100):
        s, h = _random_state(rng), _random_horizon(rng, 0.01)
        state = {"x": s[0:3], "v": s[6:9], "q": Rotation.from_euler("ZYX", s[5:2:-1]).as_quat(), "w": s[9:12]}
        flat = {
            "x": h.position[0],
            "x_dot": h.velocity[0],
            "x_ddot": h.acceleration[0],
            "x_dddot": np.zeros(3),
            "x_ddddot": np.zeros(3),
            "yaw": h.yaw[0],
            "yaw_dot": (h.yaw[1] - h.yaw[0]) / h.dt,
        }
        expected = theirs.update(0.0, state, flat)["cmd_motor_thrusts"]  # N per rotor = our thrust input
        np.testing.assert_allclose(ctrl.compute(s, h).u, expected, rtol=1e-11, atol=1e-12)


def test_an_omega_squared_vehicle_is_commanded_in_force_over_k():
    """The paper's input is omega^2: u = f / k. With k = 2 N/(rad/s)^2 the command is half RotorPy's thrust."""
    paper = load_vehicle("paper")
    rotors = tuple(r.__class__(r.position, r.spin, 2.0, r.yaw_moment_coefficient) for r in paper.rotors)
    vehicle = paper.__class__(**{**paper.__dict__, "rotors": rotors, "name": "paper-k2"})
    params = vehicle.to_quad_params()
    ctrl = RotorPySE3(params, vehicle)
    theirs = SE3Control(vehicle.to_rotorpy_params(motor_model=False))
    rng = np.random.default_rng(4)
    for _ in range(20):
        s, h = _random_state(rng), _random_horizon(rng, 0.1)
        expected = theirs.update(0.0, rotorpy_state(s), flat_output(h))["cmd_motor_thrusts"] / 2.0
        np.testing.assert_allclose(ctrl.compute(s, h).u, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        ctrl.compute(hover_state((0, 0, 3)), horizon_from_trajectory(make_trajectory("hover"), 0, 21, 0.1)).u,
        params.hover_u,
        atol=1e-12,
    )


def test_a_non_finite_state_gets_the_hover_input(offset):
    params = offset.to_quad_params()
    ctrl = make_controller("rotorpy-se3", params, 0.01, ControllerOptions(vehicle=offset))
    ref = horizon_from_trajectory(make_trajectory("hover"), 0.0, 21, 0.01)
    for state in (np.full(12, np.nan), np.zeros(11)):
        out = ctrl.compute(state, ref)
        assert out.status == "invalid_state" and np.array_equal(out.u, params.hover_u)


def test_registered_with_no_node_settings():
    assert CONTROLLER_SETTINGS["rotorpy-se3"] == frozenset()


def test_tracks_a_2_m_s_circle_on_the_builtin_plant(hummingbird: QuadParams):
    """4 s at 100 Hz from rest on the circle's start (1.5 s ramp to 2 m/s on a 5 m radius), the builtin plant.
    Measured RMSE 17.6 mm, worst 32.7 mm, in the ramp (the same at 50 Hz: RotorPy's law is continuous-time, and
    it asks only for the yaw rate, not the body rates the turn needs, so its attitude lags)."""
    trajectory = make_trajectory("circle", speed=2.0)
    log = fly_closed_loop(
        make_controller("rotorpy-se3", hummingbird, 0.01),
        trajectory,
        4.0,
        hummingbird,
        dt=0.01,
        initial_state=trajectory.start_state(drop=0.0),
    )
    assert len(log.t) == 400 and np.all(np.isfinite(log.states))
    assert tracking_rmse(log) < 0.025
    assert np.linalg.norm(log.states[:, 0:3] - log.reference, axis=1).max() < 0.045
