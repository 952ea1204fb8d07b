"""Trajectories against their formulas; derivatives against finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quad_common import horizon_to_msg, msg_to_horizon
from traj_gen import TRAJECTORIES, TrajectoryError, make_trajectory, sample_horizon
from quad_common.horizon import HorizonError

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
    [({"name": "nope"}, "unknown trajectory 'nope'"), ({"name": "rd1", "scale": -1.0}, "scale"),
     ({"name": "rd1", "time_scale": float("nan")}, "time_scale"), ({"name": "rd1", "offset": (0.0, 1.0)}, "offset"),
     ({"name": "step", "step_size": (float("nan"), 0.0, 0.0)}, "step_size"), ({"name": "step", "step_time": float("inf")}, "step_time"),
     ({"name": "random", "v_max": float("nan")}, "v_max"), ({"name": "random", "time_scale": 2.0}, "not scale or time_scale"),
     ({"name": "random", "yaw_amplitude": 4.0}, "yaw_amplitude"), ({"name": "random", "f_max": 0.01}, "f_min < f_max"),
     ({"name": "random", "xy_span": -1.0}, "xy_span")],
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
