"""The reference horizon's CDR codec (quad_common.horizon_cdr) against rclpy's serializer and msg_to_horizon."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_common.errors import HorizonError
from quad_common.horizon import horizon_to_msg, msg_to_horizon
from quad_common.horizon_cdr import cdr_to_horizon, horizon_to_cdr
from traj_gen import make_trajectory, sample_horizon


def _same(a, b) -> bool:
    return a.stamp_ns == b.stamp_ns and a.dt == b.dt and all(np.array_equal(x, y) for x, y in zip(a[2:], b[2:]))


@pytest.mark.parametrize("name, t, n, dt", [("rd1", 0.0, 21, 0.1), ("rd2", 7.3, 21, 0.1), ("rd3", 2.05, 51, 0.01)])
def test_encoding_is_the_message_and_decoding_is_msg_to_horizon_to_the_bit(name, t, n, dt):
    points = sample_horizon(make_trajectory(name), t, n, dt)
    t_ns = round(t * 1e9)
    data = horizon_to_cdr(points, t_ns, dt, "odom")
    msg = horizon_to_msg(points, t_ns, dt, "odom")
    assert deserialize_message(data, MultiDOFJointTrajectory) == msg  # every field, as rclpy reads the bytes
    assert len(data) == len(serialize_message(msg))  # (rclpy leaves its padding bytes unset: not compared)
    assert _same(cdr_to_horizon(data), msg_to_horizon(msg))
    assert _same(cdr_to_horizon(serialize_message(msg)), msg_to_horizon(msg))  # rclpy's own bytes


def _per_point_encoder(points, t_ns: int, dt: float, frame_id: str = "world") -> bytes:
    """horizon_to_cdr as it was before 2026-12-25 noon (a list built point by point): the reference for its bytes."""
    import math

    from quad_common.cdr import CDR_LE, string_bytes
    from quad_common.horizon_cdr import _layout

    joint = "base_link"
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    values: list[object] = [sec, nanosec, len(string_bytes(frame_id)), string_bytes(frame_id)]
    values += [1, len(string_bytes(joint)), string_bytes(joint), len(points)]
    for j, point in enumerate(points):
        px, py, pz = (float(v) for v in point.position)
        vx, vy, vz = (float(v) for v in point.velocity)
        ax, ay, az = (float(v) for v in point.acceleration)
        half = point.yaw / 2
        values += [1, px, py, pz, 0.0, 0.0, math.sin(half), math.cos(half)]
        values += [1, vx, vy, vz, 0.0, 0.0, float(point.yaw_rate), 1, ax, ay, az, 0.0, 0.0, 0.0]
        values += divmod(round(j * dt * 1e9), 1_000_000_000)
    return CDR_LE + _layout(len(points), frame_id, joint).pack(*values)


@pytest.mark.parametrize("n", [0, 1, 2, 21, 51])
def test_encoding_is_the_per_point_encoder_byte_for_byte(n):
    """Every byte, padding included, on real horizons and on points with -0.0, NaN, infinities, numpy scalars,
    lists and tuples, against the encoder it replaced; its figures (both, this run) are printed."""
    import time
    from types import SimpleNamespace

    rng = np.random.default_rng(n)
    cases = [
        sample_horizon(make_trajectory(name), t, n, 0.01 if n > 21 else 0.1) for name, t in (("rd1", 0.0), ("rd3", 9.7))
    ]
    odd = []
    for j in range(n):
        pos = rng.normal(size=3) * 10.0 ** rng.integers(-300, 300, size=3)
        vel = [-0.0, float("nan"), float("inf")] if j % 2 else tuple(rng.normal(size=3))
        odd.append(
            SimpleNamespace(
                position=pos,
                velocity=vel,
                acceleration=list(rng.normal(size=3)),
                yaw=np.float64(rng.normal() * 10),
                yaw_rate=np.float32(rng.normal()),
            )
        )
    cases.append(odd)
    for points in cases:
        for t_ns, dt, frame in ((0, 0.1, "world"), (123_456_789_012, 0.01, "odom"), (-5_000_000_001, 0.05, "")):
            assert horizon_to_cdr(points, t_ns, dt, frame) == _per_point_encoder(points, t_ns, dt, frame)
    timings = {}
    for name, encode in (("new", horizon_to_cdr), ("per point", _per_point_encoder)):
        start = time.perf_counter()
        for _ in range(200):
            encode(cases[0], 10**9, 0.01)
        timings[name] = f"{(time.perf_counter() - start) / 200 * 1e6:.0f} us"
    print(f"{n} points:", timings)


@pytest.mark.parametrize("field", ["position", "velocity", "acceleration"])
def test_a_point_vector_without_three_components_is_refused_naming_it(field):
    from types import SimpleNamespace

    good = {"position": [0.0, 0.0, 1.0], "velocity": [0.0] * 3, "acceleration": [0.0] * 3, "yaw": 0.0, "yaw_rate": 0.0}
    points = [SimpleNamespace(**good), SimpleNamespace(**{**good, field: [1.0]})]
    with pytest.raises(ValueError, match=f"reference point {field}s must have 3 components"):
        horizon_to_cdr(points, 0, 0.1)
    with pytest.raises(TypeError):  # a missing yaw rate is not taken for NaN
        horizon_to_cdr([SimpleNamespace(**{**good, "yaw_rate": None})], 0, 0.1)


def test_any_publisher_s_layout_decodes_as_the_message_does():
    """Points without velocities, with two twists, several joints: the field-by-field walk."""
    msg = horizon_to_msg(sample_horizon(make_trajectory("rd2"), 1.0, 5, 0.1), 10**9, 0.1)
    msg.joint_names = ["base_link", "other"]
    msg.points[1].velocities = []
    msg.points[2].accelerations = [msg.points[2].accelerations[0]] * 2
    assert _same(cdr_to_horizon(serialize_message(msg)), msg_to_horizon(msg))


@pytest.mark.parametrize(
    "edit, why",
    [
        (lambda m: m.points.clear(), "reference horizon is empty"),
        (lambda m: m.points[3].transforms.append(m.points[3].transforms[0]), "reference point 3 has 2 transforms"),
        (lambda m: setattr(m.points[2].transforms[0].rotation, "w", 0.0), "reference point 2 has no orientation"),
        (lambda m: setattr(m.points[1].transforms[0].translation, "x", float("nan")), "non-finite"),
        (lambda m: setattr(m.points[4].time_from_start, "sec", 9), "not evenly spaced"),
    ],
)
def test_a_bad_horizon_is_refused_with_the_message_decoder_s_reason(edit, why):
    msg = horizon_to_msg(sample_horizon(make_trajectory("rd1"), 0.0, 6, 0.1), 0, 0.1)
    edit(msg)
    data = serialize_message(msg)
    with pytest.raises(HorizonError, match=why):
        cdr_to_horizon(data)
    with pytest.raises(HorizonError, match=why):
        msg_to_horizon(msg)


def test_bytes_that_are_not_a_whole_message_are_a_horizon_error_at_every_cut():
    data = horizon_to_cdr(sample_horizon(make_trajectory("rd1"), 0.0, 4, 0.1), 0, 0.1)
    for cut in range(len(data)):
        with pytest.raises(HorizonError):
            cdr_to_horizon(data[:cut])
    with pytest.raises(HorizonError, match="not little-endian CDR"):
        cdr_to_horizon(b"\x00\x00\x00\x00" + data[4:])
    corrupt = bytearray(data)
    corrupt[44:48] = (2**31).to_bytes(4, "little")  # the number of points
    with pytest.raises(HorizonError, match="a sequence of 2147483648 elements"):
        cdr_to_horizon(bytes(corrupt))
