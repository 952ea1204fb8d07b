"""bags.info: per-topic counts, times, rates and offered QoS of a bag, checked against a bag written here."""

from __future__ import annotations

from pathlib import Path

import pytest
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from std_msgs.msg import String

from nnmpc_controller.bags.info import BagReadError, parse_offered_qos, read_bag_info
from nnmpc_controller.bags.recorder import McapRecorder, OfferedQos, offered_qos_yaml

LATCHED = OfferedQos(depth=1000, durability="transient_local")
TWO_PUBLISHERS = (OfferedQos(), OfferedQos(history="unknown", depth=0, reliability="best_effort"))


def _write(path: Path) -> None:
    data = serialize_message(String(data="x"))
    with McapRecorder(path, metadata={"vehicle": "paper", "rate_hz": "10.0"}) as rec:
        rec.add_topic("/a", "std_msgs/msg/String", offered_qos_yaml([LATCHED]))
        rec.add_topic("/b", "std_msgs/msg/String", offered_qos_yaml(list(TWO_PUBLISHERS)))
        rec.add_topic("/empty", "std_msgs/msg/String")
        for k in range(11):  # /a: 11 messages 100 ms apart from 1 s
            rec.write("/a", 1_000_000_000 + k * 100_000_000, data)
        rec.write("/b", 500_000_000, data)  # /b: one message, before /a starts


def test_counts_times_rates_and_qos_of_each_topic(tmp_path):
    bag = tmp_path / "b.mcap"
    _write(bag)
    info = read_bag_info(bag)
    assert [t.name for t in info.topics] == ["/a", "/b", "/empty"]
    a, b, empty = info.topics
    assert (a.type, a.serialization_format, a.count, a.first_ns, a.last_ns) == (
        "std_msgs/msg/String",
        "cdr",
        11,
        1_000_000_000,
        2_000_000_000,
    )
    assert a.rate_hz == pytest.approx(10.0, rel=1e-12)
    assert (b.count, b.rate_hz, empty.count, empty.rate_hz, empty.first_ns) == (1, None, 0, None, None)
    assert a.offered_qos == (LATCHED,) and b.offered_qos == TWO_PUBLISHERS
    assert empty.offered_qos == (OfferedQos(),)  # the recorder's default profile
    assert (info.start_ns, info.end_ns, info.duration_ns, info.message_count) == (
        500_000_000,
        2_000_000_000,
        1_500_000_000,
        12,
    )
    assert info.finished and info.flight == {"vehicle": "paper", "rate_hz": "10.0"} and info.ros_distro == "unknown"
    assert info.size_bytes == bag.stat().st_size


def test_the_counts_are_those_an_independent_reader_finds(tmp_path):
    bag = tmp_path / "b.mcap"
    _write(bag)
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        start, end = reader.start_time, reader.end_time
    info = read_bag_info(bag)
    assert {t.name: t.count for t in info.topics} == counts
    assert (info.start_ns, info.end_ns) == (start, end - 1)  # rosbags' end is one past the last message


def test_a_killed_recorders_bag_is_described_up_to_its_last_complete_chunk(tmp_path):
    bag = tmp_path / "b.mcap"
    _write(bag)
    whole = read_bag_info(bag)
    data = bag.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: data.rfind(b"\x89MCAP0\r\n") - 200])  # the footer, the summary and more are gone
    info = read_bag_info(cut)
    assert not info.finished and info.message_count == whole.message_count
    assert [t.name for t in info.topics] == ["/a", "/b", "/empty"]


@pytest.mark.parametrize(
    "content, message",
    [(None, "no such bag file"), (b"", "empty file"), (b"not an mcap file", "not an MCAP file")],
)
def test_what_is_not_a_bag_is_named(tmp_path, content, message):
    path = tmp_path / "x.mcap"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(BagReadError, match=message) as caught:
        read_bag_info(path)
    assert str(path) in str(caught.value)


def test_offered_qos_text_round_trips_and_other_text_gives_none():
    profiles = (LATCHED, *TWO_PUBLISHERS)
    assert parse_offered_qos(offered_qos_yaml(list(profiles))) == profiles
    assert parse_offered_qos("") == () and parse_offered_qos("{a: 1}") == () and parse_offered_qos("[: x") == ()
