"""What a bag holds, without rclpy: per topic its type, message count, first and last log time, rate and QoS.

One reading serves both ``ros2 bag info`` (rosbag2's layout) and ``nnmpc bag info`` (with the rates, the
offered QoS and the flight's ``nnmpc_flight`` metadata, or ``--json``); the printing lives with each command.
The file is read record by record (:func:`~nnmpc_controller.bags.reader.iter_records`), not from its summary,
so the counts are the messages actually in it, and a bag whose recorder was killed (no summary, no footer)
is described up to its last complete chunk (``finished`` says which it was).

The QoS is what the recorder stored per channel: rosbag2's ``offered_qos_profiles`` metadata, one profile
per publisher the recorder saw when it subscribed (history, depth, reliability, durability, deadline,
lifespan, liveliness). A channel without it (another recorder) has no profiles.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from nnmpc_controller.bags.reader import iter_records
from nnmpc_controller.bags.recorder import FLIGHT_METADATA, OfferedQos
from nnmpc_controller.errors import BagReadError

__all__ = ["BagInfo", "BagReadError", "TopicInfo", "parse_offered_qos", "read_bag_info"]

_ROSBAG2_METADATA = "rosbag2"  # rosbag2's MCAP plugin keeps its metadata.yaml in a metadata record of this name


@dataclass(frozen=True)
class TopicInfo:
    """One channel of the bag: its topic, type, encoding, messages and the QoS its publishers offered."""

    name: str
    type: str
    serialization_format: str
    count: int = 0
    first_ns: int | None = None  # log time of its first message
    last_ns: int | None = None
    offered_qos: tuple[OfferedQos, ...] = ()

    @property
    def rate_hz(self) -> float | None:
        """Messages per second of log time, (count - 1) / (last - first); None with fewer than two or no span."""
        if self.count < 2 or self.first_ns is None or self.last_ns is None or self.last_ns <= self.first_ns:
            return None
        return (self.count - 1) / ((self.last_ns - self.first_ns) * 1e-9)

    def to_json(self) -> dict[str, Any]:
        """Plain values for ``nnmpc bag info --json``."""
        return {
            "name": self.name,
            "type": self.type,
            "serialization_format": self.serialization_format,
            "count": self.count,
            "first_ns": self.first_ns,
            "last_ns": self.last_ns,
            "rate_hz": self.rate_hz,
            "offered_qos": [
                {"history": q.history, "depth": q.depth, "reliability": q.reliability, "durability": q.durability}
                for q in self.offered_qos
            ],
        }


@dataclass(frozen=True)
class BagInfo:
    """A whole bag: file, size, time span, messages, topics (sorted by name) and the flight's metadata."""

    path: Path
    size_bytes: int
    topics: tuple[TopicInfo, ...]
    start_ns: int | None = None
    end_ns: int | None = None
    finished: bool = True  # False: no footer (a killed recorder), described up to its last complete chunk
    storage_id: str = "mcap"
    ros_distro: str = "unknown"
    flight: dict[str, str] = field(default_factory=dict)

    @property
    def message_count(self) -> int:
        """Messages in the bag, every topic."""
        return sum(t.count for t in self.topics)

    @property
    def duration_ns(self) -> int:
        """Last minus first log time over every message (0 for an empty bag)."""
        return 0 if self.start_ns is None or self.end_ns is None else self.end_ns - self.start_ns

    def to_json(self) -> dict[str, Any]:
        """Plain values for ``nnmpc bag info --json``."""
        return {
            "path": str(self.path),
            "size_bytes": self.size_bytes,
            "storage_id": self.storage_id,
            "finished": self.finished,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": self.duration_ns * 1e-9,
            "message_count": self.message_count,
            "flight": dict(self.flight),
            "topics": [t.to_json() for t in self.topics],
        }


def _duration_ns(value: Any) -> int:
    if isinstance(value, dict):
        return int(value.get("sec", 0)) * 1_000_000_000 + int(value.get("nsec", 0))
    return int(value)


def parse_offered_qos(text: str) -> tuple[OfferedQos, ...]:
    """rosbag2's ``offered_qos_profiles`` YAML (as :func:`~nnmpc_controller.bags.recorder.offered_qos_yaml`
    writes it) as profiles; () for text that is not such a list."""
    try:
        loaded = yaml.safe_load(text) if text else None
    except yaml.YAMLError:
        return ()
    if not isinstance(loaded, list):
        return ()
    default = OfferedQos()
    profiles = []
    for entry in loaded:
        if not isinstance(entry, dict):
            return ()
        profiles.append(
            OfferedQos(
                history=str(entry.get("history", default.history)),
                depth=int(entry.get("depth", default.depth)),
                reliability=str(entry.get("reliability", default.reliability)),
                durability=str(entry.get("durability", default.durability)),
                deadline_ns=_duration_ns(entry.get("deadline", default.deadline_ns)),
                lifespan_ns=_duration_ns(entry.get("lifespan", default.lifespan_ns)),
                liveliness=str(entry.get("liveliness", default.liveliness)),
                liveliness_lease_duration_ns=_duration_ns(
                    entry.get("liveliness_lease_duration", default.liveliness_lease_duration_ns)
                ),
                avoid_ros_namespace_conventions=bool(entry.get("avoid_ros_namespace_conventions", False)),
            )
        )
    return tuple(profiles)


def _ros_distro(metadata: dict[str, str]) -> str:
    """rosbag2's ``ros_distro`` from its serialized metadata.yaml, where a rosbag2 recording has one."""
    try:
        loaded = yaml.safe_load(metadata.get("serialized_metadata", "")) or {}
        return str(loaded["rosbag2_bagfile_information"]["ros_distro"]) or "unknown"
    except (yaml.YAMLError, KeyError, TypeError):
        return "unknown"


@dataclass
class _Channel:
    topic: str
    schema_id: int
    encoding: str
    qos: tuple[OfferedQos, ...]
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None


def read_bag_info(path: Path | str) -> BagInfo:
    """Describe the MCAP bag at ``path``. Raises BagReadError naming the file when it is not a readable bag."""
    from mcap.records import Channel, Footer, Message, Metadata, Schema

    path = Path(path)
    schemas: dict[int, str] = {}
    channels: dict[int, _Channel] = {}
    flight: dict[str, str] = {}
    distro = "unknown"
    finished = False
    for record in iter_records(path):
        if isinstance(record, Message) and record.channel_id in channels:
            c = channels[record.channel_id]
            c.count += 1
            c.first_ns = record.log_time if c.first_ns is None else min(c.first_ns, record.log_time)
            c.last_ns = record.log_time if c.last_ns is None else max(c.last_ns, record.log_time)
        elif isinstance(record, Schema):
            schemas.setdefault(record.id, record.name)
        elif isinstance(record, Channel) and record.id not in channels:
            qos = parse_offered_qos(record.metadata.get("offered_qos_profiles", ""))
            channels[record.id] = _Channel(record.topic, record.schema_id, record.message_encoding, qos)
        elif isinstance(record, Metadata) and record.name == FLIGHT_METADATA:
            flight = dict(record.metadata)
        elif isinstance(record, Metadata) and record.name == _ROSBAG2_METADATA:
            distro = _ros_distro(dict(record.metadata))
        elif isinstance(record, Footer):
            finished = True
    topics = tuple(
        sorted(
            (
                TopicInfo(c.topic, schemas.get(c.schema_id, ""), c.encoding, c.count, c.first_ns, c.last_ns, c.qos)
                for c in channels.values()
            ),
            key=lambda t: t.name,
        )
    )
    firsts = [t.first_ns for t in topics if t.first_ns is not None]
    lasts = [t.last_ns for t in topics if t.last_ns is not None]
    return BagInfo(
        path=path,
        size_bytes=path.stat().st_size,
        topics=topics,
        start_ns=min(firsts) if firsts else None,
        end_ns=max(lasts) if lasts else None,
        finished=finished,
        ros_distro=distro,
        flight=flight,
    )
