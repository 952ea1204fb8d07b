"""Tests of the MCAP recorder library and the "recorder" node.

Files are read back with independent readers: rosbags (finished files) and the
mcap library's non-seeking reader (files of a killed recorder, which have no
summary or footer). The node tests run it as a subprocess against real DDS.
"""

from __future__ import annotations

import os
import queue
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import rclpy
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, String

from nnmpc_controller.bags.recorder import (
    DEFAULT_OFFERED_QOS,
    McapRecorder,
    RecorderError,
    SimTimeMapper,
    message_definition,
)

REPO_ROOT = Path(__file__).parents[3]
DOMAIN_ID = "41"
SIM_START_NS = 100_000_000_000  # Away from 0, which is the log time before any clock.
TICK_NS = 100_000_000  # 10 Hz of simulated time.
SEPARATOR = "=" * 80
PUBLISHER_DEPTH = 100


@pytest.fixture(scope="module", autouse=True)
def ros_env() -> Iterator[None]:
    """Keep DDS on loopback, in this file's domain, for us and our subprocesses."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        patch.setenv("ROS_DOMAIN_ID", DOMAIN_ID)
        if not os.environ.get("AMENT_PREFIX_PATH"):
            # The venv is the ament prefix holding the .msg files.
            patch.setenv("AMENT_PREFIX_PATH", sys.prefix)
        yield


@pytest.fixture
def node() -> Iterator[Node]:
    """An rclpy node in a context of its own (no signal handlers installed)."""
    context = rclpy.Context()
    rclpy.init(context=context)
    test_node = rclpy.create_node("recorder_test", context=context)
    try:
        yield test_node
    finally:
        test_node.destroy_node()
        rclpy.try_shutdown(context=context)


def clock_msg(ns: int) -> Clock:
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
    return msg


def odom_msg(ns: int, x: float) -> Odometry:
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    msg.header.frame_id = "world"
    msg.child_frame_id = "base_link"
    msg.pose.pose.position.x = x
    msg.twist.twist.linear.z = -x
    return msg


def recover(path: Path) -> list[tuple[str, int, bytes]]:
    """Read (topic, log time, data) from a possibly unfinished MCAP, up to where it ends.

    A killed recorder leaves no data end record, summary or footer, and possibly a
    truncated last record (as does a file still being written): the reader then
    runs out of bytes (EndOfFile) or unpacks a short fixed-size field (struct.error).
    """
    messages = []
    with path.open("rb") as stream:
        try:
            for _, channel, message in NonSeekingReader(stream).iter_messages(log_time_order=False):
                messages.append((channel.topic, message.log_time, message.data))
        except (EndOfFile, struct.error):
            pass
    return messages


def read_bag(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """Read a finished MCAP with rosbags: topic -> [(log time, decoded message)]."""
    result: dict[str, list[tuple[int, Any]]] = {}
    with AnyReader([path]) as reader:
        for connection, log_time, raw in reader.messages():
            result.setdefault(connection.topic, []).append((log_time, reader.deserialize(raw, connection.msgtype)))
    return result


# --- message_definition ------------------------------------------------------------------


def test_message_definition_of_odometry_is_rosbag2_format_and_decodes_with_rosbags() -> None:
    definition = message_definition("nav_msgs/msg/Odometry")

    odometry_msg = next(
        path
        for prefix in os.environ["AMENT_PREFIX_PATH"].split(os.pathsep)
        if (path := Path(prefix) / "share/nav_msgs/msg/Odometry.msg").is_file()
    )
    assert definition.startswith(f"{odometry_msg.read_text()}\n{SEPARATOR}\nMSG: ")
    for dependency in (
        "std_msgs/Header",
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/TwistWithCovariance",
        "geometry_msgs/Vector3",
        "builtin_interfaces/Time",
    ):
        assert definition.count(f"\n{SEPARATOR}\nMSG: {dependency}\n") == 1
    assert "MSG: nav_msgs/Odometry" not in definition

    typestore = get_typestore(Stores.EMPTY)
    typestore.register(get_types_from_msg(definition, "nav_msgs/msg/Odometry"))
    decoded = typestore.deserialize_cdr(serialize_message(odom_msg(SIM_START_NS + 5, 1.5)), "nav_msgs/msg/Odometry")
    assert decoded.header.stamp.sec == 100
    assert decoded.header.stamp.nanosec == 5
    assert decoded.header.frame_id == "world"
    assert decoded.pose.pose.position.x == 1.5
    assert decoded.twist.twist.linear.z == -1.5


def test_message_definition_resolves_field_syntax_depth_first_each_once(tmp_path: Path) -> None:
    texts = {
        "pkg_a/Outer": (
            "# comment mentioning pkg_z/Missing\n"
            "int32 LIMIT=5  # a constant\n"
            "string<=10 name\n"
            "wstring wide\n"
            "string<=8[<=3] labels\n"
            "Inner[<=3] bounded\n"
            "Inner[2] fixed\n"
            "pkg_b/Leaf[] leaves\n"
            "builtin_interfaces/Duration age\n"
        ),
        "pkg_a/Inner": "Deep deep\nuint8[] blob\n",
        "pkg_a/Deep": "pkg_b/Leaf leaf\n",
        "pkg_b/Leaf": "float64 value\n",
        "builtin_interfaces/Duration": "int32 sec\nuint32 nanosec\n",
    }
    for name, text in texts.items():
        package, type_name = name.split("/")
        (tmp_path / package / "msg").mkdir(parents=True, exist_ok=True)
        (tmp_path / package / "msg" / f"{type_name}.msg").write_text(text)

    definition = message_definition("pkg_a/msg/Outer", [tmp_path])

    def section(name: str) -> str:
        return f"\n{SEPARATOR}\nMSG: {name}\n{texts[name]}"

    # Each message's dependencies in sorted order, each followed at once by its own
    # (depth first: Deep before Outer's Leaf), and Leaf only once although twice needed.
    assert definition == (
        texts["pkg_a/Outer"]
        + section("builtin_interfaces/Duration")
        + section("pkg_a/Inner")
        + section("pkg_a/Deep")
        + section("pkg_b/Leaf")
    )


def test_message_definition_names_the_missing_type(tmp_path: Path) -> None:
    with pytest.raises(RecorderError, match="nav_msgs/msg/NoSuchType"):
        message_definition("nav_msgs/msg/NoSuchType")
    (tmp_path / "pkg_a" / "msg").mkdir(parents=True)
    (tmp_path / "pkg_a" / "msg" / "Outer.msg").write_text("pkg_b/Gone gone\n")
    with pytest.raises(RecorderError, match=r"pkg_b/Gone.*needed by 'pkg_a/msg/Outer'"):
        message_definition("pkg_a/msg/Outer", [tmp_path])


# --- McapRecorder --------------------------------------------------------------------------


def test_recorder_module_does_not_import_rclpy() -> None:
    check = "import sys, nnmpc_controller.bags.recorder; assert 'rclpy' not in sys.modules"
    subprocess.run([sys.executable, "-c", check], env=subprocess_env(), check=True)


def test_recorder_round_trip_read_by_rosbags(tmp_path: Path) -> None:
    path = tmp_path / "bag.mcap"
    stamps = [SIM_START_NS + i * TICK_NS for i in range(25)]
    with McapRecorder(path) as recorder:
        recorder.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        recorder.add_topic("/odom", "nav_msgs/msg/Odometry")
        recorder.add_topic("/odom", "nav_msgs/msg/Odometry")  # Same type again: a no-op.
        for i, ns in enumerate(stamps):
            recorder.write("/clock", ns, serialize_message(clock_msg(ns)))
            recorder.write("/odom", ns, serialize_message(odom_msg(ns, float(i))), ns - 1)
        assert recorder.counts == {"/clock": 25, "/odom": 25}

    with Reader(path) as reader:
        assert reader.message_count == 50
        topics = reader.topics
        assert {name: info.msgcount for name, info in topics.items()} == {
            "/clock": 25,
            "/odom": 25,
        }
        assert topics["/odom"].msgtype == "nav_msgs/msg/Odometry"
        qos = topics["/odom"].connections[0].ext.offered_qos_profiles
        assert len(qos) == 1
        assert qos[0].reliability == QosReliability.RELIABLE
        assert qos[0].durability == QosDurability.VOLATILE
        assert qos[0].depth == 10

    bag = read_bag(path)
    assert [t for t, _ in bag["/odom"]] == stamps
    assert [t for t, _ in bag["/clock"]] == stamps
    assert [m.pose.pose.position.x for _, m in bag["/odom"]] == [float(i) for i in range(25)]
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in bag["/odom"]] == stamps
    assert bag["/odom"][3][1].child_frame_id == "base_link"

    # The mcap library sees the rosbag2 conventions, sequence numbers and publish times.
    schema_names = {"/clock": "rosgraph_msgs/msg/Clock", "/odom": "nav_msgs/msg/Odometry"}
    records: dict[str, list[tuple[int, int, int]]] = {}
    with path.open("rb") as stream:
        for schema, channel, message in NonSeekingReader(stream).iter_messages(log_time_order=False):
            assert schema is not None and schema.encoding == "ros2msg"
            assert schema.name == schema_names[channel.topic]
            assert channel.message_encoding == "cdr"
            assert channel.metadata == {"offered_qos_profiles": DEFAULT_OFFERED_QOS}
            records.setdefault(channel.topic, []).append((message.sequence, message.log_time, message.publish_time))
    assert records["/clock"] == [(i + 1, ns, ns) for i, ns in enumerate(stamps)]
    assert records["/odom"] == [(i + 1, ns, ns - 1) for i, ns in enumerate(stamps)]

    # mcap_ros2 (Foxglove's parser of ros2msg schemas) decodes it as well.
    with path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        decoded = [m for _, c, _, m in reader.iter_decoded_messages() if c.topic == "/odom"]
    assert [m.pose.pose.position.x for m in decoded] == [float(i) for i in range(25)]


def test_recorder_flushes_chunks_by_log_time_before_close(tmp_path: Path) -> None:
    path = tmp_path / "bag.mcap"
    recorder = McapRecorder(path, chunk_flush_period_ns=1_000_000_000)
    try:
        recorder.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        # 0.0 .. 3.0 s: flushes happen on the messages at 1.0, 2.0 and 3.0 s.
        for i in range(31):
            recorder.write("/clock", i * TICK_NS, serialize_message(clock_msg(i * TICK_NS)))
        recorder.write("/clock", 31 * TICK_NS, serialize_message(clock_msg(31 * TICK_NS)))

        recovered = recover(path)
        assert [t for _, t, _ in recovered] == [i * TICK_NS for i in range(31)]
        assert deserialize_message(recovered[-1][2], Clock).clock.sec == 3
    finally:
        recorder.close()
    recorder.close()  # Idempotent.
    with pytest.raises(RecorderError, match="closed"):
        recorder.write("/clock", 0, b"")
    assert len(read_bag(path)["/clock"]) == 32


def test_recorder_rejects_misuse(tmp_path: Path) -> None:
    with McapRecorder(tmp_path / "bag.mcap") as recorder:
        with pytest.raises(RecorderError, match="/nowhere"):
            recorder.write("/nowhere", 0, b"")
        recorder.add_topic("/odom", "nav_msgs/msg/Odometry")
        with pytest.raises(RecorderError, match=r"/odom.*nav_msgs/msg/Odometry"):
            recorder.add_topic("/odom", "rosgraph_msgs/msg/Clock")
        with pytest.raises(RecorderError, match="nav_msgs/msg/Missing"):
            recorder.add_topic("/missing", "nav_msgs/msg/Missing")


@pytest.mark.parametrize(
    ("relative", "reason"),
    [
        ("file.txt/x.mcap", "not a directory"),
        ("no/such/dir/x.mcap", "does not exist"),
        (".", "is a directory"),
    ],
)
def test_recorder_fails_at_open_on_unusable_path(tmp_path: Path, relative: str, reason: str) -> None:
    (tmp_path / "file.txt").write_text("not a directory")
    path = tmp_path / relative
    with pytest.raises(RecorderError, match=reason) as error:
        McapRecorder(path)
    assert str(path) in str(error.value)


def test_recorder_fails_at_open_when_path_is_unwritable() -> None:
    with pytest.raises(RecorderError, match=r"/proc/nonexistent/x\.mcap"):
        McapRecorder(Path("/proc/nonexistent/x.mcap"))


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_recorder_fails_at_open_when_disk_is_full() -> None:
    # /dev/full accepts the open and fails every write with ENOSPC, like a full disk.
    with pytest.raises(RecorderError, match=r"/dev/full.*No space left"):
        McapRecorder(Path("/dev/full"))


# --- recorder node (subprocess) ------------------------------------------------------------


def subprocess_env() -> dict[str, str]:
    env = dict(os.environ)
    source = str(REPO_ROOT / "src" / "nnmpc_controller")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [source, env.get("PYTHONPATH")]))
    env["PYTHONUNBUFFERED"] = "1"
    return env


class RecorderProcess:
    """The recorder node as a subprocess; its output lines are collected in the background."""

    def __init__(self, *ros_args: str) -> None:
        self.process = subprocess.Popen(
            [sys.executable, "-m", "nnmpc_controller.nodes.recorder", "--ros-args", *ros_args],
            env=subprocess_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self._output: list[str] = []
        self._lines: queue.Queue[str] = queue.Queue()
        self._reader = threading.Thread(target=self._collect, daemon=True)
        self._reader.start()

    def _collect(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self._output.append(line)
            self._lines.put(line)

    def wait_for_topics(self, *topics: str, timeout_s: float = 10.0) -> None:
        """Wait for a status line naming all ``topics``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self._lines.get(timeout=0.1)
            except queue.Empty:
                if self.process.poll() is not None:
                    pytest.fail(f"recorder exited early: {self.wait()[1]}")
                continue
            if line.startswith("recorder: subscribed to") and set(topics) <= set(line.split()):
                return
        pytest.fail(f"recorder did not subscribe to {topics} within {timeout_s} s")

    def wait(self, timeout_s: float = 10.0) -> tuple[int, str]:
        """Wait for the exit; return (exit code, everything it printed)."""
        code = self.process.wait(timeout=timeout_s)
        self._reader.join(timeout=timeout_s)
        return code, "".join(self._output)

    def stop(self, sig: signal.Signals) -> tuple[int, str]:
        """Send ``sig``, then ``wait``."""
        self.process.send_signal(sig)
        return self.wait()

    def kill(self) -> None:
        """Make sure the process is gone (for ``finally`` blocks)."""
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait()


def wait_for_subscribers(publishers: dict[Publisher, int], timeout_s: float = 10.0) -> None:
    """Wait until each publisher sees at least the given number of subscriptions.

    The graph is updated by the middleware in the background, so no spinning is needed.
    """
    deadline = time.monotonic() + timeout_s
    while any(p.get_subscription_count() < n for p, n in publishers.items()):
        assert time.monotonic() < deadline, "recorder subscriptions not matched"
        time.sleep(0.05)
    # Graph discovery can run slightly ahead of the endpoints' match.
    time.sleep(0.2)


@pytest.fixture
def sim_publishers(node: Node) -> tuple[Publisher, Publisher]:
    """Publishers of /clock and /odom, as a simulator would have them.

    Deep enough to hold every message of a test: with keep_last 10, a publisher
    running far ahead of a recorder slowed down by a loaded machine overwrites
    samples the recorder has not acknowledged yet, and those are lost.
    """
    return (
        node.create_publisher(Clock, "/clock", PUBLISHER_DEPTH),
        node.create_publisher(Odometry, "/odom", PUBLISHER_DEPTH),
    )


def publish_sim(clock_pub: Publisher, odom_pub: Publisher, ticks: int) -> list[int]:
    """Publish /clock and a stamped /odom per 10 Hz simulated tick, 5x faster than real time.

    Returns:
        The simulated times published, in ns.
    """
    stamps = [SIM_START_NS + i * TICK_NS for i in range(ticks)]
    for i, ns in enumerate(stamps):
        clock_pub.publish(clock_msg(ns))
        odom_pub.publish(odom_msg(ns, float(i)))
    return stamps


def bag_topics(path: Path) -> set[str]:
    with Reader(path) as reader:
        return set(reader.topics)


@pytest.mark.graph
def test_node_records_until_sigint(tmp_path: Path, sim_publishers: tuple[Publisher, Publisher]) -> None:
    clock_pub, odom_pub = sim_publishers
    path = tmp_path / "run.mcap"
    recorder = RecorderProcess("-p", f"bag_path:={path}", "-p", "use_sim_time:=true")
    try:
        recorder.wait_for_topics("/clock", "/odom")
        # The recorder's sim-time clock subscribes to /clock too.
        wait_for_subscribers({clock_pub: 2, odom_pub: 1})
        stamps = publish_sim(clock_pub, odom_pub, 21)
        # Acked means the recorder's DDS reader has everything; let its callbacks run too.
        assert clock_pub.wait_for_all_acked(Duration(seconds=5))
        assert odom_pub.wait_for_all_acked(Duration(seconds=5))
        time.sleep(0.3)
        code, output = recorder.stop(signal.SIGINT)
    finally:
        recorder.kill()

    assert code == 0, output
    assert "/clock=21" in output and "/odom=21" in output  # The exit summary.
    bag = read_bag(path)
    assert [t for t, _ in bag["/odom"]] == stamps
    assert [t for t, _ in bag["/clock"]] == stamps
    assert [m.pose.pose.position.x for _, m in bag["/odom"]] == [float(i) for i in range(21)]
    assert [m.clock.sec * 10**9 + m.clock.nanosec for _, m in bag["/clock"]] == stamps
    assert {"/clock", "/odom", "/rosout", "/parameter_events"} <= bag_topics(path)
    # Log time never runs ahead of simulated time, whatever the topic.
    assert max(t for messages in bag.values() for t, _ in messages) == stamps[-1]


@pytest.mark.graph
def test_node_sigkill_keeps_flushed_chunks(tmp_path: Path, sim_publishers: tuple[Publisher, Publisher]) -> None:
    clock_pub, odom_pub = sim_publishers
    path = tmp_path / "killed.mcap"
    flush_period_ns = 1_000_000_000
    recorder = RecorderProcess("-p", f"bag_path:={path}", "-p", "use_sim_time:=true", "-p", "chunk_flush_period_s:=1.0")
    try:
        recorder.wait_for_topics("/clock", "/odom")
        wait_for_subscribers({clock_pub: 2, odom_pub: 1})
        stamps = publish_sim(clock_pub, odom_pub, 31)  # 3 s of simulated time.
        # Wait until more than 2 s of simulated time is on disk, then kill without warning.
        deadline = time.monotonic() + 10
        while max((t for topic, t, _ in recover(path) if topic == "/odom"), default=0) < (stamps[-1] - flush_period_ns):
            assert time.monotonic() < deadline, "recorder never flushed"
            time.sleep(0.1)
        recorder.process.send_signal(signal.SIGKILL)
        recorder.process.wait(timeout=10)
    finally:
        recorder.kill()

    odom = [(t, deserialize_message(data, Odometry)) for topic, t, data in recover(path) if topic == "/odom"]
    # A prefix of what was published, with nothing reordered or corrupted ...
    assert [t for t, _ in odom] == stamps[: len(odom)]
    assert [m.pose.pose.position.x for _, m in odom] == [float(i) for i in range(len(odom))]
    # ... losing at most one flush period of simulated time.
    assert odom[-1][0] >= stamps[-1] - flush_period_ns


@pytest.mark.graph
def test_node_discovers_with_paused_clock_and_finishes_on_sigterm(tmp_path: Path, node: Node) -> None:
    path = tmp_path / "paused.mcap"
    chatter = node.create_publisher(String, "/chatter", PUBLISHER_DEPTH)
    recorder = RecorderProcess(
        "-p",
        f"bag_path:={path}",
        "-p",
        "use_sim_time:=true",
        "-p",
        "exclude_topics:=['/parameter_events']",
    )
    try:
        # No /clock is ever published: discovery must run on a steady timer.
        recorder.wait_for_topics("/chatter")
        wait_for_subscribers({chatter: 1})
        for text in ("a", "b", "c"):
            chatter.publish(String(data=text))
        assert chatter.wait_for_all_acked(Duration(seconds=5))
        time.sleep(0.3)
        code, output = recorder.stop(signal.SIGTERM)
    finally:
        recorder.kill()

    assert code == 0, output
    bag = read_bag(path)
    assert [(t, m.data) for t, m in bag["/chatter"]] == [(0, "a"), (0, "b"), (0, "c")]
    assert "/parameter_events" not in bag_topics(path)


def test_node_startup_errors_exit_2(tmp_path: Path) -> None:
    (tmp_path / "file.txt").write_text("")
    bad_path = tmp_path / "file.txt" / "x.mcap"
    missing = RecorderProcess("-p", "use_sim_time:=true")
    unwritable = RecorderProcess("-p", f"bag_path:={bad_path}")
    out_of_range = RecorderProcess("-p", f"bag_path:={tmp_path / 'ok.mcap'}", "-p", "discovery_period_s:=100.0")
    try:
        results = [p.wait(timeout_s=20) for p in (missing, unwritable, out_of_range)]
    finally:
        for p in (missing, unwritable, out_of_range):
            p.kill()

    (missing_code, missing_err), (bad_code, bad_err), (range_code, range_err) = results
    assert missing_code == 2 and "bag_path" in missing_err
    assert bad_code == 2 and str(bad_path) in bad_err
    assert range_code == 2 and "discovery_period_s" in range_err


def test_sim_time_mapper_places_by_publication_not_by_arrival() -> None:
    mapper = SimTimeMapper()
    assert mapper.mark(100, 0) == []
    assert mapper.place(150, "cmd0") is None  # no /clock after it yet: it must wait
    # /clock of tick 1, published at 200, arrives: cmd0 (published at 150) belongs to tick 0.
    assert mapper.mark(200, 100_000_000) == [(0, "cmd0")]
    assert mapper.place(120, "late") == 0  # taken late, published during tick 0
    assert mapper.place(250, "cmd1") is None
    assert mapper.place(260, "cmd1b") is None
    assert mapper.mark(300, 200_000_000) == [(100_000_000, "cmd1"), (100_000_000, "cmd1b")]
    assert mapper.place(50, "before any clock") == 0
    assert mapper.place(400, "end") is None
    assert mapper.flush() == [(200_000_000, "end")]
    assert SimTimeMapper().flush() == []


@pytest.mark.graph
def test_node_logs_unstamped_messages_at_the_tick_they_were_published_in(tmp_path: Path, node: Node) -> None:
    """Bursts of /clock and an unstamped command, as fast as DDS goes: arrival order varies, log times do not."""
    clock_pub = node.create_publisher(Clock, "/clock", PUBLISHER_DEPTH)
    cmd_pub = node.create_publisher(Float64MultiArray, "/cmd", PUBLISHER_DEPTH)
    path = tmp_path / "unstamped.mcap"
    recorder = RecorderProcess("-p", f"bag_path:={path}", "-p", "use_sim_time:=true")
    ticks = 60
    try:
        recorder.wait_for_topics("/clock", "/cmd")
        wait_for_subscribers({clock_pub: 2, cmd_pub: 1})
        for i in range(ticks):
            clock_pub.publish(clock_msg(SIM_START_NS + i * TICK_NS))
            cmd_pub.publish(Float64MultiArray(data=[float(i)]))
        assert clock_pub.wait_for_all_acked(Duration(seconds=5))
        assert cmd_pub.wait_for_all_acked(Duration(seconds=5))
        code, output = recorder.stop(signal.SIGINT)
    finally:
        recorder.kill()
    assert code == 0, output
    bag = read_bag(path)
    assert [(t, m.data[0]) for t, m in bag["/cmd"]] == [(SIM_START_NS + i * TICK_NS, float(i)) for i in range(ticks)]


def test_flight_metadata_is_written_after_the_header_and_read_back_by_three_readers(tmp_path: Path) -> None:
    from nnmpc_controller.bags.reader import read_metadata
    from nnmpc_controller.bags.recorder import FLIGHT_METADATA
    from nnmpc_controller.nodes.recorder import parse_metadata

    meta = parse_metadata(["vehicle=hummingbird", "vehicle_hash=abc123", "rate_hz=100.0", "note=a=b"])
    assert meta == {"vehicle": "hummingbird", "vehicle_hash": "abc123", "rate_hz": "100.0", "note": "a=b"}
    path = tmp_path / "bag.mcap"
    with McapRecorder(path, metadata=meta) as recorder:
        recorder.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        for i in range(5):
            recorder.write(
                "/clock", SIM_START_NS + i * TICK_NS, serialize_message(clock_msg(SIM_START_NS + i * TICK_NS))
            )
    assert read_metadata(path) == meta  # ours: the records before the first chunk
    with path.open("rb") as stream:  # mcap's own indexed reader
        records = list(make_reader(stream).iter_metadata())
    assert [(r.name, r.metadata) for r in records] == [(FLIGHT_METADATA, meta)]
    with Reader(path) as reader:  # rosbags, the independent reader, still reads every message
        assert reader.message_count == 5
    plain = tmp_path / "plain.mcap"
    with McapRecorder(plain) as recorder:
        recorder.add_topic("/clock", "rosgraph_msgs/msg/Clock")
    assert read_metadata(plain) == {}


def test_a_metadata_entry_without_key_and_value_is_refused_by_name() -> None:
    from nnmpc_controller.nodes.recorder import parse_metadata

    for bad in ("novalue", "=x"):
        with pytest.raises(RecorderError, match="'metadata'"):
            parse_metadata([bad])
