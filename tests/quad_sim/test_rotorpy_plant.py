"""The rotorpy plant against exact answers: the builtin plant (everything RotorPy adds turned off), equilibrium,
the frame and rotor mappings, the wind's direction and seeding, and the errors that name their field."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quad_common.dynamics import rotation_matrix, state_derivative
from quad_common.errors import InvalidParameterError, VehicleError
from quad_common.params import QuadParams
from quad_common.vehicle import load_vehicle
from quad_sim.rotorpy_plant import RotorPyConfig, RotorPyPlant, from_rotorpy_state, to_rotorpy_state
from quad_sim.simulator import SimConfig, Simulator, make_plant

DT = 0.01  # 100 Hz ticks
OFF = RotorPyConfig(aero=False, motor_lag=False)  # rigid body only: what the builtin plant integrates
START = np.r_[0.0, 0.0, 2.0, np.zeros(9)]


def _plant(vehicle: str, options: RotorPyConfig = OFF, config: SimConfig | None = None, state=START) -> RotorPyPlant:
    return RotorPyPlant.from_vehicle(
        vehicle, load_vehicle(vehicle).to_quad_params(), config or SimConfig(), state, options
    )


def _excitation_commands(params: QuadParams, n: int, att_wn: float, accel: float) -> np.ndarray:
    """Hover plus small per-rotor perturbations, different on every rotor, that keep the vehicle within a few metres.

    An open-loop sequence that stays near a point must be designed with feedback (the vehicle alone is a chain of
    integrators): a small-angle PD law around (0, 0, 2) driven by sinusoids of unrelated frequencies flies the
    builtin plant once, and its commands are recorded; both plants then replay them open loop.
    """
    mixer, inertia = params.mixer_array(), params.inertia_matrix()
    sim = Simulator(params.aero_off, SimConfig(), state=START)
    freq = 2 * np.pi * np.array([0.37, 0.53, 0.71])
    out = []
    for k in range(n):
        t, s = k * DT, sim.state
        a = -(s[0:3] - START[0:3]) - 1.6 * s[6:9] + accel * np.sin(freq * t) * np.array([1.0, 1.0, 0.5])
        phi, theta, psi = s[3:6]
        thrust = params.m * (params.g + a[2]) / (math.cos(phi) * math.cos(theta))
        eta_d = np.array(
            [
                (a[0] * math.sin(psi) - a[1] * math.cos(psi)) / params.g,
                (a[0] * math.cos(psi) + a[1] * math.sin(psi)) / params.g,
                0.5 * math.sin(2 * np.pi * 0.29 * t),
            ]
        )
        alpha = -(att_wn**2) * (s[3:6] - eta_d) - 2 * att_wn * s[9:12]
        u = np.clip(np.linalg.solve(mixer, np.r_[thrust, inertia @ alpha]), params.u_min, params.u_max)
        out.append(u)
        sim.step(u, DT)
    return np.array(out)


@pytest.mark.parametrize(
    "vehicle, att_wn, accel",
    [("hummingbird", 8.0, 2.0), ("paper", 2.0, 1.0)],  # the paper's vehicle: 330 times the roll inertia, gentler
)
def test_with_aero_motor_lag_and_wind_off_rotorpy_and_builtin_agree_to_0_1_mm_over_10_s(vehicle, att_wn, accel):
    params = load_vehicle(vehicle).to_quad_params()
    commands = _excitation_commands(params, 1000, att_wn, accel)
    builtin = make_plant("builtin", vehicle, params.aero_off, SimConfig(), START)
    rotorpy = make_plant("rotorpy", vehicle, params, SimConfig(), START, OFF)
    error, states = [], []
    for u in commands:
        builtin.step(u, DT)
        rotorpy.step(u, DT)
        error.append(np.abs(rotorpy.state[0:3] - builtin.state[0:3]).max())
        states.append(builtin.state.copy())
    x = np.array(states)
    # The flight is not trivial: it moves, tilts, yaws, and every rotor is commanded differently; yet stays close.
    assert 0.3 < np.abs(x[:, 0:3] - START[0:3]).max() < 3.0
    assert np.abs(x[:, 3:5]).max() > 0.05 and np.abs(x[:, 5]).max() > 0.3
    assert np.std(commands - commands.mean(axis=1, keepdims=True)) > 0.01 * params.hover_u[0]
    assert max(error) < 1e-4, f"worst position difference {max(error):.3e} m"


def test_the_disturbance_d_acts_on_rotorpy_as_on_the_builtin_plant():
    params = load_vehicle("hummingbird").to_quad_params()
    config = SimConfig(disturbance_std_linear=0.5, disturbance_std_angular=2.0, seed=11)
    builtin = Simulator(params, config, state=START)
    rotorpy = _plant("hummingbird", config=config)
    undisturbed = _plant("hummingbird")
    for _ in range(100):
        for plant in (builtin, rotorpy, undisturbed):
            plant.step(params.hover_u, DT)
        assert np.abs(rotorpy.state[0:3] - builtin.state[0:3]).max() < 1e-9
    assert np.abs(rotorpy.state - undisturbed.state).max() > 1e-2  # it did act


@pytest.mark.parametrize("options", [OFF, RotorPyConfig()], ids=["all-off", "aero-and-motor-lag-on"])
def test_hover_is_an_equilibrium_of_the_rotorpy_plant(options):
    plant = _plant("hummingbird", options, state=np.r_[0.5, -1.0, 1.0, 0.0, 0.0, 0.7, np.zeros(6)])
    start = plant.state.copy()
    for _ in range(100):  # 1 s
        plant.step(plant.params.hover_u, DT)
        assert np.abs(plant.state[0:3] - start[0:3]).max() < 1e-9
    assert plant.time == pytest.approx(1.0)


def test_the_quaternion_is_scalar_last_and_rotorpy_s_rotation_is_ours():
    # A pure yaw of 90 degrees: [x, y, z, w] = [0, 0, sin 45, cos 45] in RotorPy's (and scipy's) order.
    q = to_rotorpy_state(np.r_[0, 0, 0, 0, 0, math.pi / 2, np.zeros(6)], np.zeros(4))["q"]
    np.testing.assert_allclose(q, [0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)], atol=1e-15)
    state = np.array([1.0, -2.0, 3.0, 0.3, -0.2, 1.0, 0.4, -0.5, 0.6, 0.7, -0.8, 0.9])
    rstate = to_rotorpy_state(state, [400.0, 410.0, 420.0, 430.0], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(Rotation.from_quat(rstate["q"]).as_matrix(), rotation_matrix(0.3, -0.2, 1.0), atol=1e-15)
    assert rstate["x"].tolist() == [1.0, -2.0, 3.0] and rstate["v"].tolist() == [0.4, -0.5, 0.6]  # world, both
    assert rstate["w"].tolist() == [0.7, -0.8, 0.9]  # body rates, body axes, both
    assert rstate["rotor_speeds"].tolist() == [400.0, 410.0, 420.0, 430.0] and rstate["wind"].tolist() == [1, 2, 3]
    np.testing.assert_allclose(from_rotorpy_state(rstate), state, atol=1e-15)


def test_yaw_keeps_counting_past_pi_as_the_builtin_s_integrated_angle_does():
    plant = _plant("hummingbird", state=np.r_[0, 0, 2.0, 0, 0, 3.0, 0, 0, 0, 0, 0, 1.0])
    for _ in range(50):
        plant.step(plant.params.hover_u, DT)  # the hover moments cancel: r stays 1 rad/s
    assert plant.state[5] == pytest.approx(3.5, abs=1e-9)


@pytest.mark.parametrize("vehicle", ["hummingbird", "paper"])
@pytest.mark.parametrize("rotor", [0, 1, 2, 3])
def test_more_thrust_on_one_rotor_accelerates_as_our_mixer_says(vehicle, rotor):
    # A tilted, rotating state, so the frames and the gyroscopic term count too.
    state = np.array([0.0, 0.0, 2.0, 0.3, -0.2, 1.0, 0.4, -0.5, 0.6, 0.7, -0.8, 0.9])
    plant = _plant(vehicle, state=state)
    params = plant.params
    u = np.array(params.hover_u)
    u[rotor] *= 1.2
    got = plant.accelerations(u)
    want = state_derivative(state, u, params.aero_off)
    np.testing.assert_allclose(got[0:3], want[6:9], atol=1e-9)  # world linear acceleration
    np.testing.assert_allclose(got[3:6], want[9:12], atol=1e-9)  # body angular acceleration
    # From rest, the extra thrust of one rotor gives the signs of the mixer's column: roll y_i, pitch -x_i, yaw -spin_i.
    level = _plant(vehicle, state=START)
    extra = level.accelerations(u)[3:6] - level.accelerations(params.hover_u)[3:6]
    column = params.mixer_array()[1:4, rotor]
    spec = load_vehicle(vehicle).rotors[rotor]
    assert np.sign(column).tolist() == np.sign([spec.position[1], -spec.position[0], -spec.spin]).tolist()
    for axis in range(3):
        if column[axis] == 0.0:
            assert abs(extra[axis]) < 1e-12
        else:
            assert np.sign(extra[axis]) == np.sign(column[axis])


def test_a_constant_wind_drags_the_vehicle_along_it():
    wind = 3.0
    still = _plant("hummingbird", RotorPyConfig())
    windy = _plant("hummingbird", RotorPyConfig(wind="constant", wind_velocity=(wind, 0.0, 0.0)))
    # RotorPy's terms at hover in a head-on wind W (airspeed -W along body x): parasitic drag c_Dx W^2 and rotor drag
    # 4 k_d omega W along +x, translational lift 4 k_h W^2 up.
    rp, omega = windy.multirotor, float(still.rotor_speed[0])
    want = np.array([rp.c_Dx * wind**2 + 4 * rp.k_d * omega * wind, 0.0, 4 * rp.k_h * wind**2]) / rp.mass
    np.testing.assert_allclose(windy.accelerations(still.params.hover_u, wind=(wind, 0, 0))[0:3], want, atol=1e-9)
    for _ in range(20):
        still.step(still.params.hover_u, DT)
        windy.step(windy.params.hover_u, DT)
    assert windy.wind_velocity.tolist() == [wind, 0.0, 0.0]
    assert windy.state[6] > 0.05 and abs(windy.state[7]) < 1e-6  # along the wind
    assert np.abs(still.state[6:9]).max() < 1e-12


def test_the_sinusoid_wind_is_sampled_once_per_tick_at_its_start():
    options = RotorPyConfig(
        wind="sinusoid", wind_amplitude=(1.0, 2.0, 0.5), wind_frequency=(0.5, 1.0, 2.0), wind_phase=(0.0, 0.1, 0.2)
    )
    plant = _plant("hummingbird", options)
    for k in range(5):
        plant.step(plant.params.hover_u, DT)
        t = k * DT
        want = [
            1.0 * math.sin(2 * math.pi * 0.5 * t),
            2.0 * math.sin(2 * math.pi * (t + 0.1)),
            0.5 * math.sin(4 * math.pi * (t + 0.2)),
        ]
        np.testing.assert_allclose(plant.wind_velocity, want, atol=1e-15)


def _dryden_flight(seed: int, draw_between: bool = False) -> np.ndarray:
    options = RotorPyConfig(wind="dryden", dryden_avg_wind=(1.0, 0.0, 0.0), dryden_sig_wind=(1.0, 1.0, 0.5))
    plant = _plant("hummingbird", options, config=SimConfig(seed=seed))
    out = []
    for _ in range(30):
        if draw_between:
            np.random.uniform(size=3)  # the caller's own use of numpy's global generator
        plant.step(plant.params.hover_u, DT)
        out.append(np.r_[plant.state, plant.wind_velocity])
    return np.array(out)


def test_dryden_gusts_are_seeded_by_the_sim_seed_and_leave_numpy_s_global_generator_alone():
    np.random.seed(5)
    before = np.random.get_state()[1].copy()
    first = _dryden_flight(seed=3)
    assert np.array_equal(np.random.get_state()[1], before)  # the caller's global stream is where it was
    assert np.array_equal(_dryden_flight(seed=3, draw_between=True), first)  # same seed, same gusts and flight
    other = _dryden_flight(seed=4)
    assert not np.allclose(other[:, 12:15], first[:, 12:15])
    assert np.ptp(first[:, 12]) > 1e-3  # gusts, not a constant (RotorPy's are slow: length scales of metres at 1 m/s)


def test_odometry_noise_is_the_builtin_s():
    params = load_vehicle("hummingbird").to_quad_params()
    config = SimConfig(
        noise_std_position=0.1, noise_std_attitude=0.02, noise_std_velocity=0.3, noise_std_rates=0.4, seed=9
    )
    builtin, rotorpy = Simulator(params, config, state=START), _plant("hummingbird", config=config)
    for _ in range(3):
        assert np.array_equal(rotorpy.measure(), builtin.measure())
    assert not np.array_equal(rotorpy.measure(), rotorpy.state)


def test_motor_lag_delays_the_rotors_and_turning_it_off_makes_them_follow_at_once():
    u = np.array(load_vehicle("hummingbird").to_quad_params().hover_u) * 1.3
    lagged, instant = _plant("hummingbird", RotorPyConfig(aero=False)), _plant("hummingbird")
    hover_speed = lagged.rotor_speed.copy()
    lagged.step(u, DT)
    instant.step(u, DT)
    target = hover_speed * math.sqrt(1.3)
    np.testing.assert_allclose(instant.rotor_speed, target, rtol=1e-12)
    # First order, tau_m = 5 ms: after one 10 ms tick the speed has closed 1 - exp(-2) of the gap.
    np.testing.assert_allclose(lagged.rotor_speed, target - (target - hover_speed) * math.exp(-2.0), rtol=1e-6)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"wind": "gale"}, "rotorpy.wind"),
        ({"wind": "constant", "wind_velocity": (1e3, 0.0, 0.0)}, "rotorpy.wind_velocity"),
        ({"wind": "constant", "wind_velocity": (math.nan, 0.0, 0.0)}, "rotorpy.wind_velocity"),
        ({"wind": "constant", "wind_velocity": (1.0, 0.0)}, "rotorpy.wind_velocity"),
        ({"wind": "sinusoid", "wind_frequency": (-1.0, 1.0, 1.0)}, "rotorpy.wind_frequency"),
        ({"wind": "dryden", "dryden_sig_wind": (-0.1, 1.0, 1.0)}, "rotorpy.dryden_sig_wind"),
        ({"wind": "dryden", "dryden_altitude": 0.0}, "rotorpy.dryden_altitude"),
        ({"wind_velocity": (1.0, 0.0, 0.0)}, "rotorpy.wind_velocity"),  # not read with wind none
        ({"wind": "constant", "dryden_altitude": 5.0}, "rotorpy.dryden_altitude"),  # read by dryden only
        ({"wind": "constant", "aero": False}, "rotorpy.wind"),  # RotorPy's wind acts only through aerodynamics
        ({"aero": 1}, "rotorpy.aero"),
        ({"integrator": "Euler"}, "rotorpy.integrator"),
    ],
)
def test_bad_rotorpy_options_name_the_parameter(kwargs, name):
    with pytest.raises(InvalidParameterError) as err:
        RotorPyConfig(**kwargs)
    assert err.value.name == name and f"'{name}'" in str(err.value)


def test_what_rotorpy_cannot_take_is_refused_naming_the_field():
    paper = load_vehicle("paper")
    with pytest.raises(VehicleError) as err:  # no motor lag to model: tau_m = 0
        RotorPyPlant.from_vehicle("paper", paper.to_quad_params(), SimConfig(), START)
    assert err.value.field == "motor_time_constant" and "rotorpy.motor_lag" in str(err.value)
    hummingbird = load_vehicle("hummingbird")
    light = dataclasses.replace(hummingbird, gravity=9.8)
    with pytest.raises(VehicleError) as err:
        RotorPyPlant(light, light.to_quad_params(), SimConfig(), START)
    assert err.value.field == "gravity"
    with pytest.raises(VehicleError) as err:
        RotorPyPlant.from_vehicle("nope", hummingbird.to_quad_params(), SimConfig(), START)
    assert err.value.field == "name"
    heavier = hummingbird.to_quad_params().with_overrides({"m": 0.6})
    with pytest.raises(InvalidParameterError) as err:  # physics comes from the vehicle file alone
        RotorPyPlant.from_vehicle("hummingbird", heavier, SimConfig(), START)
    assert err.value.name == "m"
    with pytest.raises(InvalidParameterError) as err:  # the builtin plant reads no RotorPy option
        make_plant(
            "builtin", "hummingbird", hummingbird.to_quad_params(), SimConfig(), START, RotorPyConfig(aero=False)
        )
    assert err.value.name == "rotorpy.aero"
    with pytest.raises(InvalidParameterError) as err:
        RotorPyPlant(hummingbird, hummingbird.to_quad_params(), SimConfig(), START, rotor_speeds=[1e4] * 4)
    assert err.value.name == "rotor_speeds"
