"""The scene's hand-written CDR against rosbags' Jazzy type store, byte for byte, on random messages whose
strings and sequences of every length move each later field across its alignment boundaries; the decoders
against rosbags' and rclpy's own decoding; bad bytes rejected by name."""

from __future__ import annotations

import math

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from visualization_msgs.msg import MarkerArray

from nnmpc_controller.viz.scene import SCENE_TYPE, ScenePainter
from nnmpc_controller.viz.scene_cdr import (
    MarkerArrayCdr,
    SceneCdrError,
    marker_array_cdr,
    odometry_pose,
    path_positions,
)
from quad_common import load_vehicle

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
WORDS = ["", "a", "ab", "abc", "abcd", "world", "base_link", "ünï", "rotor_7"]  # 0 to 9 bytes and UTF-8


def _text(rng: np.random.Generator) -> str:
    return WORDS[rng.integers(len(WORDS))]


def _header(rng: np.random.Generator) -> object:
    stamp = T["builtin_interfaces/msg/Time"](sec=int(rng.integers(-(2**31), 2**31)), nanosec=int(rng.integers(2**32)))
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id=_text(rng))


def _random_marker(rng: np.random.Generator) -> object:
    def doubles(n: int) -> list[float]:
        return [float(v) for v in rng.normal(size=n) * 10.0 ** rng.integers(-3, 4)]

    def floats(n: int) -> list[float]:  # float32 fields: values a float32 holds exactly round-trip
        return [float(np.float32(v)) for v in rng.random(n)]

    n_points, n_colors, n_uv = (int(rng.integers(0, 6)) for _ in range(3))
    px, py, pz, qx, qy, qz, qw, sx, sy, sz = doubles(10)
    return T["visualization_msgs/msg/Marker"](
        header=_header(rng),
        ns=_text(rng),
        id=int(rng.integers(-(2**31), 2**31)),
        type=int(rng.integers(0, 12)),
        action=int(rng.integers(0, 4)),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=px, y=py, z=pz),
            orientation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        ),
        scale=T["geometry_msgs/msg/Vector3"](x=sx, y=sy, z=sz),
        color=T["std_msgs/msg/ColorRGBA"](*floats(4)),
        lifetime=T["builtin_interfaces/msg/Duration"](sec=int(rng.integers(0, 100)), nanosec=int(rng.integers(2**32))),
        frame_locked=bool(rng.integers(2)),
        points=[T["geometry_msgs/msg/Point"](*doubles(3)) for _ in range(n_points)],
        colors=[T["std_msgs/msg/ColorRGBA"](*floats(4)) for _ in range(n_colors)],
        texture_resource=_text(rng),
        texture=T["sensor_msgs/msg/CompressedImage"](
            header=_header(rng),
            format=_text(rng),
            data=rng.integers(0, 256, size=int(rng.integers(0, 10))).astype(np.uint8),
        ),
        uv_coordinates=[T["visualization_msgs/msg/UVCoordinate"](*floats(2)) for _ in range(n_uv)],
        text=_text(rng),
        mesh_resource=_text(rng),
        mesh_file=T["visualization_msgs/msg/MeshFile"](
            filename=_text(rng), data=rng.integers(0, 256, size=int(rng.integers(0, 10))).astype(np.uint8)
        ),
        mesh_use_embedded_materials=bool(rng.integers(2)),
    )


def _rosbags(markers: list[object]) -> bytes:
    return bytes(STORE.serialize_cdr(T[SCENE_TYPE](markers=markers), SCENE_TYPE))


@pytest.mark.parametrize("seed", range(40))
def test_a_random_marker_array_is_written_as_the_type_store_writes_it(seed):
    rng = np.random.default_rng(seed)
    markers = [_random_marker(rng) for _ in range(int(rng.integers(0, 7)))]
    data = marker_array_cdr(markers)
    assert data == _rosbags(markers)
    decoded = deserialize_message(data, MarkerArray)  # rclpy's C type support reads it too
    assert [m.ns for m in decoded.markers] == [m.ns for m in markers]
    assert [len(m.points) for m in decoded.markers] == [len(m.points) for m in markers]


def test_the_cached_prefix_is_restamped_and_rebuilt_when_its_key_changes():
    rng = np.random.default_rng(7)
    fixed = [_random_marker(rng) for _ in range(3)]
    rest = [_random_marker(rng) for _ in range(2)]
    stamp = T["builtin_interfaces/msg/Time"](sec=0, nanosec=0)
    for m in fixed:  # the painter's contract: one stamp object in every header of the fixed markers
        m.header.stamp = stamp
        m.texture.header.stamp = stamp
    writer = MarkerArrayCdr(fixed)
    for sec, nanosec, frame in [(1, 2, "base_link"), (5, 999_999_999, "base_link"), (-3, 0, "body"), (9, 1, "b")]:
        stamp.sec, stamp.nanosec = sec, nanosec
        for m in fixed:
            m.header.frame_id = frame  # what the key stands for
        rest[0].points = rest[0].points[:-1] if rest[0].points else [T["geometry_msgs/msg/Point"](1.0, 2.0, 3.0)]
        assert writer.cdr(sec, nanosec, rest, key=frame) == _rosbags([*fixed, *rest])
    assert writer.cdr(9, 1, rest[:1], key="b") == _rosbags([*fixed, rest[0]])  # fewer markers after: rebuilt


def _odometry_bytes(rng: np.random.Generator) -> tuple[bytes, Odometry]:
    msg = Odometry()
    msg.header.stamp.sec = int(rng.integers(-(2**31), 2**31))
    msg.header.stamp.nanosec = int(rng.integers(10**9))
    msg.header.frame_id, msg.child_frame_id = _text(rng), _text(rng)
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z, q.x, q.y, q.z, q.w = (float(v) for v in rng.normal(size=7))
    msg.pose.covariance = rng.normal(size=36).tolist()
    msg.twist.twist.linear.x = float(rng.normal())
    return serialize_message(msg), msg


@pytest.mark.parametrize("seed", range(20))
def test_the_odometry_pose_is_read_as_rclpy_and_the_type_store_read_it(seed):
    data, msg = _odometry_bytes(np.random.default_rng(seed))
    sec, nanosec, child, pose = odometry_pose(data)
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    assert (sec, nanosec, child) == (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.child_frame_id)
    assert pose == (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
    theirs = STORE.deserialize_cdr(data, "nav_msgs/msg/Odometry")
    assert pose[:3] == (theirs.pose.pose.position.x, theirs.pose.pose.position.y, theirs.pose.pose.position.z)


@pytest.mark.parametrize("seed", range(20))
def test_the_path_positions_are_read_as_the_type_store_reads_them(seed):
    rng = np.random.default_rng(seed)
    poses = []
    for _ in range(int(rng.integers(0, 30))):
        x, y, z = (float(v) for v in rng.normal(size=3))
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=x, y=y, z=z),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        )
        poses.append(T["geometry_msgs/msg/PoseStamped"](header=_header(rng), pose=pose))
    data = bytes(STORE.serialize_cdr(T["nav_msgs/msg/Path"](header=_header(rng), poses=poses), "nav_msgs/msg/Path"))
    assert path_positions(data) == [(p.pose.position.x, p.pose.position.y, p.pose.position.z) for p in poses]


def test_bytes_that_are_not_the_message_are_refused_by_name():
    data, _ = _odometry_bytes(np.random.default_rng(0))
    path = bytes(
        STORE.serialize_cdr(
            T["nav_msgs/msg/Path"](header=_header(np.random.default_rng(1)), poses=[]), "nav_msgs/msg/Path"
        )
    )
    with pytest.raises(SceneCdrError, match=r"nav_msgs/msg/Odometry: truncated"):
        odometry_pose(data[:60])
    with pytest.raises(SceneCdrError, match="not little-endian CDR"):
        odometry_pose(b"\x00\x00\x00\x00" + data[4:])
    past_the_end = len(data) - 15  # the frame's length, read at payload byte 8, its bytes from byte 12 on
    with pytest.raises(SceneCdrError, match="a string of"):
        odometry_pose(data[:12] + past_the_end.to_bytes(4, "little") + data[16:])
    with pytest.raises(SceneCdrError, match="a sequence of 1000000 elements"):  # more than the bytes could hold
        odometry_pose(data[:12] + (10**6).to_bytes(4, "little") + data[16:])
    huge = path[:-4] + (10**6).to_bytes(4, "little")
    with pytest.raises(SceneCdrError, match=r"nav_msgs/msg/Path: 1000000 poses"):
        path_positions(huge)
    with pytest.raises(SceneCdrError, match=r"nav_msgs/msg/Path: truncated"):
        one_pose = (1).to_bytes(4, "little") + bytes(8) + (1).to_bytes(4, "little") + b"\x00"  # stamp, frame ""
        path_positions(path[:-4] + one_pose + bytes(48))  # 7 doubles need 56 (after their padding)


@pytest.mark.parametrize("vehicle", ["paper", "hummingbird", "crazyflie"])
def test_every_scene_of_a_flight_is_the_type_stores_serialization_of_the_painters_markers(vehicle):
    """The painter's bytes against rosbags' serialization of its own marker objects, at every tick of a 3 s
    flight at 100 Hz, with the reference and prediction of each tick held before its scene."""
    from nnmpc_controller.nodes.controller_messages import path_cdr
    from quad_common.horizon_cdr import horizon_to_cdr
    from traj_gen import make_trajectory
    from traj_gen.trajectories import sample_horizon

    trajectory = make_trajectory("rd2")

    painter = ScenePainter(load_vehicle(vehicle), history_s=1.0, history_period_s=0.1)
    for k in range(300):
        t_ns, s = k * 10_000_000, 0.01 * k
        painter.hold("/quad/reference", horizon_to_cdr(sample_horizon(trajectory, 0.01 * k, 50, 0.01), t_ns, 0.01))
        predicted = np.array([[math.cos(s + 0.1 * j), math.sin(s + 0.1 * j), 1.0 + 0.01 * j] for j in range(20)])
        painter.hold("/nnmpc/predicted_path", path_cdr(t_ns, predicted, 0.01))
        msg = Odometry()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
        msg.header.frame_id, msg.child_frame_id = "world", "base_link" if k < 150 else "body"
        msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = math.cos(s), math.sin(s), 1.0
        msg.pose.pose.orientation.w = 1.0
        scene = painter.scene(serialize_message(msg))
        assert scene == bytes(STORE.serialize_cdr(painter.markers(), SCENE_TYPE)), k
    decoded = deserialize_message(scene, MarkerArray)
    assert {m.header.frame_id for m in decoded.markers if m.ns == "vehicle"} == {"body"}
    assert len(next(m for m in decoded.markers if m.ns == "flown_path").points) == 11
