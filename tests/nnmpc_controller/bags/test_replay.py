"""`nnmpc replay`: a replay recorded again by the recorder gives back the same messages and timing."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from nnmpc_controller.bags.recorder import McapRecorder
from nnmpc_controller.nodes.recorder import TfFromOdometry
from quad_common.conversions import command_to_msg, ns_to_stamp, state_to_odometry

pytestmark = pytest.mark.graph  # flies through the ROS 2 graph (processes and DDS); `make test-fast` leaves it out

BIN = Path(sys.executable).parent
TICKS = 40


def source_bag(path: Path) -> Path:
    """Clock, odometry, commands, and /tf as the recorder writes it (a type rclpy cannot publish here)."""
    tf = TfFromOdometry()
    with McapRecorder(path) as rec:
        rec.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        rec.add_topic("/quad/odom", "nav_msgs/msg/Odometry")
        rec.add_topic("/quad/rotor_cmd", "std_msgs/msg/Float64MultiArray")
        rec.add_topic("/tf", tf.MSG_TYPE, definition=tf.definition)
        for k in range(TICKS):
            t_ns = k * 100_000_000
            clock = Clock()
            ns_to_stamp(t_ns, clock.clock)
            state = np.zeros(12)
            state[0] = 0.1 * k
            rec.write("/clock", t_ns, serialize_message(clock))
            odom = serialize_message(state_to_odometry(state, t_ns))
            rec.write("/quad/odom", t_ns, odom)
            rec.write("/tf", t_ns, tf.from_odometry(odom))
            rec.write("/quad/rotor_cmd", t_ns, serialize_message(command_to_msg([k, 1.0, 2.0, 3.0], t_ns)))
    return path


def messages(path: Path) -> dict[str, list[tuple[int, bytes, int]]]:
    out: dict[str, list[tuple[int, bytes, int]]] = {}
    with path.open("rb") as f:
        for _, channel, m in make_reader(f).iter_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append((m.log_time, bytes(m.data), m.publish_time))
    return out


def test_replay_round_trip_keeps_messages_and_timing(tmp_path):
    src = source_bag(tmp_path / "src.mcap")
    copy = tmp_path / "copy.mcap"
    recorder = subprocess.Popen(
        [
            str(BIN / "ros2"),
            "run",
            "nnmpc_controller",
            "recorder",
            "--ros-args",
            "-p",
            f"bag_path:={copy}",
            "-p",
            "use_sim_time:=true",
            "-p",
            "discovery_period_s:=0.05",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not copy.exists() and time.monotonic() < deadline:  # the recorder has started (it opens the bag first)
            time.sleep(0.05)
        time.sleep(0.5)  # and is discovering; the replay itself waits for its subscriptions
        rate = 4.0
        out = subprocess.run(
            [str(BIN / "nnmpc"), "replay", str(src), "--rate", str(rate), "--quiet"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        # /tf is left out (tf2_msgs is not installed), named once, and the rest goes out: exit 0.
        assert out.returncode == 0, out.stderr
        assert f"sent {3 * TICKS} messages" in out.stderr
        assert out.stderr.count("leaving out") == 1, out.stderr
        assert "leaving out /tf: message type 'tf2_msgs/msg/TFMessage' is not installed here" in out.stderr
        time.sleep(0.5)
        recorder.send_signal(signal.SIGINT)
        recorder.wait(timeout=30)
    finally:
        if recorder.poll() is None:
            recorder.kill()
    original, again = messages(src), messages(copy)
    # The recorder derives /tf from the replayed odometry: the copy holds the bag's own /tf, byte for byte.
    for topic in ("/clock", "/quad/odom", "/quad/rotor_cmd", "/tf"):
        assert [(t, d) for t, d, _ in again[topic]] == [(t, d) for t, d, _ in original[topic]], topic
    # The replay was paced: its send times span the recording divided by the rate (a lower bound).
    sent = [p for _, _, p in again["/quad/odom"]]
    assert (sent[-1] - sent[0]) * 1e-9 >= 0.95 * (TICKS - 1) * 0.1 / rate


def test_replay_rejects_bad_input(tmp_path):
    src = source_bag(tmp_path / "src.mcap")
    for args, message in (
        ([str(tmp_path / "none.mcap")], "no such bag file"),
        ([str(src), "--topics", "/nope"], "/nope"),
        ([str(src), "--rate", "0"], "--rate"),
        ([str(src), "--strict"], "/tf: message type 'tf2_msgs/msg/TFMessage' is not installed here"),
        ([str(src), "--topics", "/quad/odom", "/tf"], "/tf: message type 'tf2_msgs/msg/TFMessage'"),
    ):
        out = subprocess.run(
            [str(BIN / "nnmpc"), "replay", *args, "--quiet"], capture_output=True, text=True, timeout=60
        )
        assert out.returncode == 1 and message in out.stderr, out.stderr
