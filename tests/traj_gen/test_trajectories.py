"""Trajectories against their formulas; derivatives against finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quad_common import horizon_to_msg, msg_to_horizon
from quad_common.horizon import HorizonError
from traj_gen import TRAJECTORIES, TrajectoryError, make_trajectory, sample_horizon

W = 0.2 * math.pi
TIMES = np.linspace(0.0, 12.0, 37)


@pytest.mark.parametrize(
    "name, formula",
    [
        ("rd1", lambda t: [3 * math.sin(W * t), 3 * math.cos(W * t), 3.0]),
        ("rd2", lambda t: [3 * math.sin(W * t), 2 + 3 * math.cos(W * t), 2 + math.cos(W * t)]),
        ("rd3", lambda t: [-6 * math.sin(W * t), -6 * math.sin(W * t) * math.cos(W * t), 7 + 6 * math.cos(W * t)]),
        ("hover", lambda t: [0.0, 0.0, 3.0]),
    ],
)
def test_positions_match_design_formulas(name, formula):
    traj = make_trajectory(name)
    for t in TIMES:
        np.testing.assert_allclose(traj(t).position, formula(t), atol=1e-12)


@pytest.mark.parametrize("name", ["rd1", "rd2", "rd3", "hover", "random"])
@pytest.mark.parametrize("time_scale", [1.0, 0.75])
def test_derivatives_match_central_differences(name, time_scale):
    options = {"seed": 5} if name == "random" else {"time_scale": time_scale, "scale": 1.3}
    traj = make_trajectory(name, **options)
    h = 1e-5
    for t in TIMES:
        p = traj(t)
        fd_v = (traj(t + h).position - traj(t - h).position) / (2 * h)
        fd_a = (traj(t + h).velocity - traj(t - h).velocity) / (2 * h)
        fd_yaw = (traj(t + h).yaw - traj(t - h).yaw) / (2 * h)
        np.testing.assert_allclose(p.velocity, fd_v, atol=1e-6)
        np.testing.assert_allclose(p.acceleration, fd_a, atol=1e-6)
        assert p.yaw_rate == pytest.approx(fd_yaw, abs=1e-6)


def test_step_jumps_at_step_time():
    traj = make_trajectory("step", step_time=2.0, step_size=(1.0, -0.5, 0.25))
    np.testing.assert_allclose(traj(1.999).position, [0, 0, 3])
    np.testing.assert_allclose(traj(2.0).position, [1.0, -0.5, 3.25])
    assert not np.any(traj(2.5).velocity)


@pytest.mark.parametrize("seed", range(6))
def test_random_excitation_respects_bounds_and_is_seeded(seed):
    traj = make_trajectory("random", seed=seed, v_max=4.0, a_max=3.0)
    ts = np.arange(0.0, 120.0, 0.05)
    v = np.array([np.linalg.norm(traj(t).velocity) for t in ts])
    a = np.array([np.linalg.norm(traj(t).acceleration) for t in ts])
    z = np.array([traj(t).position[2] for t in ts])
    assert v.max() <= 4.0 + 1e-9 and a.max() <= 3.0 + 1e-9
    assert v.max() > 1.0  # it does excite
    assert z.min() >= 2.0 - 1e-9
    again = make_trajectory("random", seed=seed, v_max=4.0, a_max=3.0)
    np.testing.assert_array_equal(traj(7.3).position, again(7.3).position)
    other = make_trajectory("random", seed=seed + 100, v_max=4.0, a_max=3.0)
    assert not np.allclose(traj(7.3).position, other(7.3).position)


def test_random_excitation_collect_options_keep_their_bounds():
    """The options `nnmpc collect` uses: wide, slow, with yaw held within +-yaw_amplitude."""
    traj = make_trajectory("random", seed=3, v_max=8.0, a_max=4.0, yaw_amplitude=0.4, f_max=0.15, xy_span=20.0)
    ts = np.arange(0.0, 120.0, 0.05)
    pts = [traj(t) for t in ts]
    v = np.array([np.linalg.norm(p.velocity) for p in pts])
    a = np.array([np.linalg.norm(p.acceleration) for p in pts])
    yaw = np.array([p.yaw for p in pts])
    assert v.max() <= 8.0 + 1e-9 and a.max() <= 4.0 + 1e-9 and np.abs(yaw).max() <= 0.4 + 1e-9
    assert v.max() > 3.0  # faster than the default span allows at this a_max
    narrow = make_trajectory("random", seed=3, v_max=8.0, a_max=4.0, f_max=0.15)
    assert v.max() > 1.5 * max(np.linalg.norm(narrow(t).velocity) for t in ts)
    flat = make_trajectory("random", seed=3, yaw_amplitude=0.0)
    assert all(flat(t).yaw == 0.0 for t in ts[:50])


def test_offset_scale_and_start_state():
    traj = make_trajectory("rd1", offset=(1.0, 2.0, 3.0), scale=2.0)
    np.testing.assert_allclose(traj(0.0).position, [1.0, 8.0, 9.0])
    start = traj.start_state()
    np.testing.assert_allclose(start[:3], [1.0, 8.0, 8.0])  # 1 m below, at rest
    assert not np.any(start[6:])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"name": "nope"}, "unknown trajectory 'nope'"),
        ({"name": "rd1", "scale": -1.0}, "scale"),
        ({"name": "rd1", "time_scale": float("nan")}, "time_scale"),
        ({"name": "rd1", "offset": (0.0, 1.0)}, "offset"),
        ({"name": "step", "step_size": (float("nan"), 0.0, 0.0)}, "step_size"),
        ({"name": "step", "step_time": float("inf")}, "step_time"),
        ({"name": "random", "v_max": float("nan")}, "v_max"),
        ({"name": "random", "time_scale": 2.0}, "not scale or time_scale"),
        ({"name": "random", "yaw_amplitude": 4.0}, "yaw_amplitude"),
        ({"name": "random", "f_max": 0.01}, "f_min < f_max"),
        ({"name": "random", "xy_span": -1.0}, "xy_span"),
    ],
)
def test_bad_options_are_named(kwargs, match):
    name = kwargs.pop("name")
    with pytest.raises(TrajectoryError, match=match):
        make_trajectory(name, **kwargs)


def test_registry_lists_every_required_name():
    assert {"rd1", "rd2", "rd3", "hover", "step", "random"} <= set(TRAJECTORIES)


def test_horizon_message_round_trip_and_shift():
    traj = make_trajectory("rd3")
    points = sample_horizon(traj, 1.2, 21, 0.1)
    msg = horizon_to_msg(points, 1_200_000_000, 0.1)
    assert len(msg.points) == 21 and msg.header.frame_id == "world"
    h = msg_to_horizon(msg)
    assert h.stamp_ns == 1_200_000_000 and h.dt == pytest.approx(0.1)
    np.testing.assert_allclose(h.position, [p.position for p in points], atol=1e-12)
    np.testing.assert_allclose(h.velocity, [p.velocity for p in points], atol=1e-12)
    np.testing.assert_allclose(h.acceleration, [p.acceleration for p in points], atol=1e-12)
    later = h.shifted(1_500_000_000)
    np.testing.assert_allclose(later.position[0], traj(1.5).position, atol=1e-12)
    assert later.stamp_ns == 1_500_000_000 and len(later) == 21


def test_bad_horizon_messages_are_rejected():
    traj = make_trajectory("rd1")
    msg = horizon_to_msg(sample_horizon(traj, 0.0, 3, 0.1), 0, 0.1)
    msg.points[1].transforms[0].translation.x = float("nan")
    with pytest.raises(HorizonError, match="non-finite"):
        msg_to_horizon(msg)
    msg.points[1].transforms[0].translation.x = 0.0
    msg.points[2].transforms[0].rotation.w = 0.0
    with pytest.raises(HorizonError, match="orientation"):
        msg_to_horizon(msg)
    msg.points[2].transforms[0].rotation.w = 1.0
    msg.points[0].transforms[0].translation.y = 2e6
    with pytest.raises(HorizonError, match=r"position 2e\+06 m is beyond \+-1e\+06 m"):
        msg_to_horizon(msg)
    msg.points[0].transforms[0].translation.y = 0.0
    msg.points[1].velocities[0].linear.z = -1e154
    with pytest.raises(HorizonError, match="velocity 1e\\+154 m/s is beyond"):
        msg_to_horizon(msg)
    msg.points = []
    with pytest.raises(HorizonError, match="empty"):
        msg_to_horizon(msg)


def test_yaw_from_a_non_unit_quaternion():
    msg = horizon_to_msg(sample_horizon(make_trajectory("hover"), 0.0, 2, 0.1), 0, 0.1)
    q = msg.points[0].transforms[0].rotation
    q.x, q.y, q.z, q.w = 0.0, 0.0, 2.0 * math.sin(0.4), 2.0 * math.cos(0.4)  # yaw 0.8, |q| = 2
    assert msg_to_horizon(msg).yaw[0] == pytest.approx(0.8, abs=1e-12)


# --- speed sweeps: circle and lemniscate (issue 14; Salzmann et al., RA-L 2023) ---------------------------------


def _sweep_ramp(speed: float) -> float:
    """The default ramp: 1.5 speed / 2 m/s^2 (smoothstep's peak slope 1.5, RAMP_ACCEL 2 m/s^2)."""
    return 0.75 * speed


@pytest.mark.parametrize("name", ["circle", "lemniscate"])
@pytest.mark.parametrize("options", [{}, {"speed": 12.0}, {"speed": 2.0, "height": 1.5, "ramp_s": 0.7}])
def test_sweep_derivatives_match_central_differences_in_and_after_the_ramp(name, options):
    traj = make_trajectory(name, **options)
    ramp = options.get("ramp_s", _sweep_ramp(options.get("speed", 4.0)))
    inside = np.linspace(0.0, ramp, 41)[1:-1] + 1e-3 * ramp  # 39 points strictly inside the ramp
    times = np.concatenate([[-0.2], inside, np.linspace(ramp + 0.01, ramp + 12.0, 37)])
    h = 1e-5
    for t in times:
        p = traj(t)
        fd_v = (traj(t + h).position - traj(t - h).position) / (2 * h)
        fd_a = (traj(t + h).velocity - traj(t - h).velocity) / (2 * h)
        np.testing.assert_allclose(p.velocity, fd_v, atol=1e-6 * max(1.0, np.abs(p.velocity).max()))
        np.testing.assert_allclose(p.acceleration, fd_a, atol=1e-6 * max(1.0, np.abs(p.acceleration).max()))
        assert p.yaw == 0.0 and p.yaw_rate == 0.0


@pytest.mark.parametrize("name, first", [("circle", [0.0, 5.0, 3.0]), ("lemniscate", [0.0, 0.0, 3.0])])
def test_sweep_starts_at_rest_and_its_acceleration_is_continuous(name, first):
    """Smoothstep ramp: v(0) = 0 and a(0) = 0 exactly (the hover it starts from); a is continuous at both ends."""
    traj = make_trajectory(name)
    ramp = _sweep_ramp(4.0)
    for t in (-1.0, -1e-9, 0.0):
        np.testing.assert_array_equal(traj(t).position, first)
        assert not np.any(traj(t).velocity) and not np.any(traj(t).acceleration)
    assert np.linalg.norm(traj(1e-6).acceleration) < 1e-5  # a(0+) -> 0: |a| ~ 6 speed t / ramp^2
    for field_ in ("position", "velocity", "acceleration"):
        left, at = getattr(traj(ramp - 1e-9), field_), getattr(traj(ramp), field_)
        np.testing.assert_allclose(left, at, atol=1e-7)
    start = traj.start_state()
    np.testing.assert_allclose(start[:3], np.array(first) - [0.0, 0.0, 1.0])  # 1 m below, at rest
    assert not np.any(start[3:])


@pytest.mark.parametrize(
    "options", [{}, {"speed": 2.0}, {"speed": 12.0}, {"radius": 2.5, "height": 1.5, "speed": 8.0, "ramp_s": 2.0}]
)
def test_circle_after_the_ramp_flies_at_speed_on_the_exact_circle(options):
    traj = make_trajectory("circle", **options)
    speed, radius, height = options.get("speed", 4.0), options.get("radius", 5.0), options.get("height", 3.0)
    ramp = options.get("ramp_s", _sweep_ramp(speed))
    for t in np.linspace(ramp, ramp + 20.0, 101):
        p = traj(t)
        assert np.linalg.norm(p.velocity) == pytest.approx(speed, abs=1e-12)
        assert math.hypot(p.position[0], p.position[1]) == pytest.approx(radius, abs=1e-12)
        assert p.position[2] == height and p.velocity[2] == 0.0 and p.acceleration[2] == 0.0
        np.testing.assert_allclose(
            p.acceleration[:2], -p.position[:2] * speed**2 / radius**2, atol=1e-12
        )  # centripetal only


def test_circle_is_rd1_delayed_by_half_its_ramp():
    """Same orientation as R_d1: at R_d1's radius, height and speed the circle is R_d1 delayed by ramp_s / 2 after the ramp."""
    circle, rd1 = make_trajectory("circle", radius=3.0, height=3.0, speed=3 * W, ramp_s=2.0), make_trajectory("rd1")
    for t in np.linspace(2.0, 25.0, 47):
        a, b = circle(t), rd1(t - 1.0)
        np.testing.assert_allclose(a.position, b.position, atol=1e-12)
        np.testing.assert_allclose(a.velocity, b.velocity, atol=1e-12)
        np.testing.assert_allclose(a.acceleration, b.acceleration, atol=1e-12)


@pytest.mark.parametrize("speed", [2.0, 4.0, 12.0])
def test_circle_default_ramp_holds_the_tangential_acceleration_at_2(speed):
    traj = make_trajectory("circle", speed=speed)
    ramp = _sweep_ramp(speed)

    def tangential(t):
        p = traj(t)
        return float(p.acceleration @ p.velocity / np.linalg.norm(p.velocity))

    assert tangential(ramp / 2) == pytest.approx(2.0, abs=1e-12)  # the peak, at mid-ramp
    assert max(tangential(t) for t in np.linspace(1e-3, ramp, 2001)) <= 2.0 + 1e-12
    assert np.linalg.norm(traj(ramp).velocity) == pytest.approx(speed, abs=1e-12)


def test_circle_flies_the_sweeps_top_speed():
    traj = make_trajectory("circle", speed=12)
    p = traj(9.0 + 3.7)  # the default ramp is 9 s at 12 m/s
    assert np.linalg.norm(p.velocity) == pytest.approx(12.0, abs=1e-12)
    assert np.linalg.norm(p.acceleration) == pytest.approx(144.0 / 5.0, abs=1e-12)


@pytest.mark.parametrize(
    "options", [{}, {"speed": 2.0}, {"speed": 12.0}, {"size": 3.0, "height": 2.0, "speed": 6.0, "ramp_s": 1.0}]
)
def test_lemniscate_is_gerono_with_peak_speed_speed(options):
    traj = make_trajectory("lemniscate", **options)
    speed, a, height = options.get("speed", 4.0), options.get("size", 5.0), options.get("height", 3.0)
    ramp = options.get("ramp_s", _sweep_ramp(speed))
    rate = speed / (a * math.sqrt(2.0))  # max |dq/dphi| = a sqrt(2), at phi = k pi
    period = 2 * math.pi / rate
    for t in np.linspace(ramp, ramp + period, 23):
        phi = rate * (t - ramp / 2)
        np.testing.assert_allclose(
            traj(t).position, [a * math.sin(phi), a * math.sin(phi) * math.cos(phi), height], atol=1e-12
        )
    dense = np.linspace(ramp, ramp + period, 40001)
    speeds = np.array([np.linalg.norm(traj(t).velocity) for t in dense])
    assert speeds.max() <= speed + 1e-12 and speeds.max() == pytest.approx(speed, abs=1e-6)
    # |dq/dphi|^2 = a^2 (c + (2c - 1)^2) with c = cos^2 phi is least at c = 3/8: a^2 7/16, so min |v| = speed sqrt(7/32)
    assert speeds.min() == pytest.approx(speed * math.sqrt(7.0 / 32.0), abs=1e-6)
    in_ramp = [np.linalg.norm(traj(t).velocity) for t in np.linspace(0.0, ramp, 2001)]
    assert max(in_ramp) <= speed + 1e-12
    phi_c = math.pi * math.ceil(
        rate * ramp / (2 * math.pi)
    )  # the first phi = k pi at or after the ramp (phi = rate ramp / 2)
    crossing = ramp / 2 + phi_c / rate  # the centre, where the peak is
    np.testing.assert_allclose(traj(crossing).position, [0.0, 0.0, height], atol=1e-12)
    assert np.linalg.norm(traj(crossing).velocity) == pytest.approx(speed, abs=1e-12)


@pytest.mark.parametrize("speed, size", [(4.0, 5.0), (12.0, 5.0), (3.0, 2.0)])
def test_lemniscate_period_is_two_pi_over_its_phase_rate(speed, size):
    traj = make_trajectory("lemniscate", speed=speed, size=size)
    ramp, period = _sweep_ramp(speed), 2 * math.pi * size * math.sqrt(2.0) / speed
    for t in np.linspace(ramp, ramp + period, 29):
        now, later, half = traj(t), traj(t + period), traj(t + period / 2)
        np.testing.assert_allclose(later.position, now.position, atol=1e-9)
        np.testing.assert_allclose(later.velocity, now.velocity, atol=1e-9)
        np.testing.assert_allclose(later.acceleration, now.acceleration, atol=1e-9)
        np.testing.assert_allclose(
            half.position, [-now.position[0], now.position[1], now.position[2]], atol=1e-9
        )  # mirrored


def test_sweeps_take_an_offset_and_are_listed():
    assert {"circle", "lemniscate"} <= set(TRAJECTORIES)
    base, moved = make_trajectory("circle", height=1.5), make_trajectory("circle", height=1.5, offset=(1.0, 2.0, 3.0))
    for t in (0.0, 1.3, 7.9):
        np.testing.assert_array_equal(moved(t).position, base(t).position + np.array([1.0, 2.0, 3.0]))
        np.testing.assert_array_equal(moved(t).velocity, base(t).velocity)
    np.testing.assert_allclose(moved.start_state()[:3], [1.0, 7.0, 3.5])


@pytest.mark.parametrize(
    "name, kwargs, field_, match",
    [
        ("circle", {"radius": 0.0}, "radius", "radius"),
        ("circle", {"radius": -2.0}, "radius", "radius"),
        ("lemniscate", {"size": 0.0}, "size", "size"),
        ("lemniscate", {"size": float("inf")}, "size", "size"),
        ("circle", {"speed": 0.0}, "speed", "speed"),
        ("lemniscate", {"speed": -4.0}, "speed", "speed"),
        ("circle", {"speed": float("nan")}, "speed", "speed"),
        ("circle", {"ramp_s": 0.0}, "ramp_s", "ramp_s"),
        ("lemniscate", {"ramp_s": -1.0}, "ramp_s", "ramp_s"),
        ("circle", {"height": 0.0}, "height", "height"),
        ("lemniscate", {"height": -1.0}, "height", "height"),
        ("circle", {"offset": (0.0, 0.0, -3.0)}, "offset", "ground"),
        ("lemniscate", {"radius": 2.0}, "radius", "does not take option 'radius'"),
        ("circle", {"size": 2.0}, "size", "does not take option 'size'"),
        ("rd1", {"speed": 8.0}, "speed", "'rd1' does not take"),
        ("random", {"height": 2.0}, "height", "height"),
        ("circle", {"time_scale": 2.0}, "time_scale", "not scale or time_scale"),
        ("lemniscate", {"scale": 2.0}, "scale", "not scale or time_scale"),
    ],
)
def test_sweep_bad_options_are_refused_by_name(name, kwargs, field_, match):
    with pytest.raises(TrajectoryError, match=match) as info:
        make_trajectory(name, **kwargs)
    assert info.value.field == field_
