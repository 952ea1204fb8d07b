"""Crash-tolerant MCAP recording of serialized ROS 2 messages, without rclpy.

The files are laid out the way rosbag2's MCAP storage plugin writes them
(profile ``ros2``, ``ros2msg`` schemas, ``cdr`` channels carrying an
``offered_qos_profiles`` metadata entry), so ``ros2 bag``, Foxglove, rosbags
and the mcap tools read them. Chunks are finalised periodically in log time,
so a killed process leaves a file whose flushed chunks a non-seeking MCAP
reader can still recover.
"""

from __future__ import annotations

import bisect
import os
from collections.abc import Callable, Mapping, Sequence
from contextlib import suppress
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import BinaryIO, Generic, TypeVar

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from nnmpc_controller.errors import RecorderError

__all__ = [
    "DEFAULT_OFFERED_QOS",
    "FLIGHT_METADATA",
    "INFINITE_DURATION_NS",
    "McapRecorder",
    "OfferedQos",
    "RecorderError",
    "SimTimeMapper",
    "message_definition",
    "offered_qos_yaml",
]

FLIGHT_METADATA = "nnmpc_flight"  # the MCAP metadata record naming what a flight flew (vehicle, plant, rate)

_LIBRARY = f"nnmpc_controller.bags.recorder; {LIBRARY_IDENTIFIER}"

_T = TypeVar("_T")

# Separator rosbag2 (LocalMessageDefinitionSource) puts between concatenated .msg texts.
_DEFINITION_SEPARATOR = "=" * 80

_BUILTIN_TYPES = frozenset(
    {
        "bool",
        "byte",
        "char",
        "float32",
        "float64",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
        "string",
        "wstring",
    }
)

INFINITE_DURATION_NS = 2**63 - 1
"""RMW_DURATION_INFINITE in nanoseconds; serialised as {sec: 9223372036, nsec: 854775807}."""


@dataclass(frozen=True)
class OfferedQos:
    """One publisher's offered QoS profile, as rosbag2 stores it per channel.

    Policies are spelled like rmw's ``rmw_qos_*_policy_to_str`` (which is what
    rosbag2 Jazzy writes): e.g. ``keep_last``, ``reliable``, ``volatile``,
    ``automatic``. The defaults describe a reliable, volatile, keep-last-10
    publisher with no deadline, lifespan or lease limits.
    """

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline_ns: int = INFINITE_DURATION_NS
    lifespan_ns: int = INFINITE_DURATION_NS
    liveliness: str = "automatic"
    liveliness_lease_duration_ns: int = INFINITE_DURATION_NS
    avoid_ros_namespace_conventions: bool = False


def offered_qos_yaml(profiles: Sequence[OfferedQos]) -> str:
    """Serialise offered QoS profiles as rosbag2 Jazzy does (yaml-cpp block style).

    Args:
        profiles: One entry per publisher of the topic.

    Returns:
        The YAML sequence text, without a trailing newline, as yaml-cpp's Dump emits it.
    """
    if not profiles:
        return "[]"

    def duration(key: str, nanoseconds: int) -> list[str]:
        sec, nsec = divmod(nanoseconds, 1_000_000_000)
        return [f"  {key}:", f"    sec: {sec}", f"    nsec: {nsec}"]

    lines: list[str] = []
    for qos in profiles:
        avoid = "true" if qos.avoid_ros_namespace_conventions else "false"
        lines += [
            f"- history: {qos.history}",
            f"  depth: {qos.depth}",
            f"  reliability: {qos.reliability}",
            f"  durability: {qos.durability}",
            *duration("deadline", qos.deadline_ns),
            *duration("lifespan", qos.lifespan_ns),
            f"  liveliness: {qos.liveliness}",
            *duration("liveliness_lease_duration", qos.liveliness_lease_duration_ns),
            f"  avoid_ros_namespace_conventions: {avoid}",
        ]
    return "\n".join(lines)


DEFAULT_OFFERED_QOS = offered_qos_yaml([OfferedQos()])
"""Offered QoS of a single default (reliable, volatile, keep_last 10) publisher."""


def _split_type(msg_type: str, package_context: str | None = None) -> tuple[str, str]:
    """Split ``pkg/msg/Type``, ``pkg/Type`` or (with a context package) ``Type``."""
    parts = msg_type.split("/")
    if len(parts) == 1 and package_context is not None:
        parts = [package_context, parts[0]]
    elif len(parts) == 3 and parts[1] == "msg":
        parts = [parts[0], parts[2]]
    if len(parts) != 2 or not all(parts):
        raise RecorderError(f"expected a message type like pkg/msg/Type, got {msg_type!r}")
    return parts[0], parts[1]


def _default_share_dirs() -> list[Path]:
    prefixes = os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
    return [Path(prefix) / "share" for prefix in prefixes if prefix]


def _field_dependencies(text: str, package: str) -> list[str]:
    """Return the non-builtin field types of a .msg text as sorted ``pkg/Type`` names.

    Sorted because rosbag2 keeps them in a ``std::set``; matching its order keeps
    our schemas byte-identical to the ones ``ros2 bag record`` writes.
    """
    dependencies: set[str] = set()
    for raw_line in text.splitlines():
        line = raw_line.strip()
        if not line or line.startswith("#"):
            continue
        # "pkg/Type[<=3] name", "string<=10 name", "int32 CONST=1": the type is the first
        # token, minus any array suffix, minus any string bound.
        base = line.split(maxsplit=1)[0].split("[", 1)[0].split("<=", 1)[0]
        if base in _BUILTIN_TYPES:
            continue
        dep_package, dep_name = _split_type(base, package)
        dependencies.add(f"{dep_package}/{dep_name}")
    return sorted(dependencies)


def _read_msg_file(dirs: Sequence[Path], package: str, type_name: str) -> str | None:
    for share in dirs:
        candidate = share / package / "msg" / f"{type_name}.msg"
        if candidate.is_file():
            return candidate.read_text(encoding="utf-8")
    return None


def message_definition(msg_type: str, share_dirs: Sequence[Path] | None = None, *, root_text: str | None = None) -> str:
    """Build the ``ros2msg`` schema text of a message type, as rosbag2 stores it.

    The type's own .msg text comes first, then every (transitive) dependency once,
    depth first, each introduced by a line of 80 ``=`` and a ``MSG: pkg/Type`` line.

    Args:
        msg_type: ``pkg/msg/Type`` (or ``pkg/Type``), e.g. ``nav_msgs/msg/Odometry``.
        share_dirs: Directories holding ``<pkg>/msg/<Type>.msg``; by default every
            ``<prefix>/share`` of ``AMENT_PREFIX_PATH``.
        root_text: the .msg text of ``msg_type`` itself, for a type not installed here
            whose dependencies are (tf2_msgs/TFMessage); dependencies still come from files.

    Returns:
        The concatenated definition text.

    Raises:
        RecorderError: The type name is malformed or a .msg file cannot be found.
    """
    dirs = _default_share_dirs() if share_dirs is None else [Path(d) for d in share_dirs]
    root = "/".join(_split_type(msg_type))
    seen = {root}
    parts: list[str] = []

    def append(name: str) -> None:
        package, type_name = _split_type(name)
        text = root_text if name == root and root_text is not None else _read_msg_file(dirs, package, type_name)
        if text is None:
            missing = repr(msg_type) if name == root else f"{name!r} (needed by {msg_type!r})"
            searched = ", ".join(str(d) for d in dirs) or "nothing: AMENT_PREFIX_PATH is empty"
            raise RecorderError(f"no .msg definition of {missing}; searched {searched}")
        parts.append(text)
        for dependency in _field_dependencies(text, package):
            if dependency not in seen:
                seen.add(dependency)
                parts.append(f"\n{_DEFINITION_SEPARATOR}\nMSG: {dependency}\n")
                append(dependency)

    append(root)
    return "".join(parts)


class McapRecorder:
    """Writes serialized (CDR) ROS 2 messages to an MCAP file, rosbag2 style.

    Usable as a context manager; ``close`` finishes the file (summary, footer).
    Until then, whenever log time has advanced by ``chunk_flush_period_ns``
    since the last flush, the open chunk is finalised and handed to the OS, so
    a SIGKILL loses at most about one flush period of messages.
    """

    def __init__(
        self,
        path: Path,
        *,
        chunk_flush_period_ns: int = 1_000_000_000,
        chunk_size: int = 256 * 1024,
        metadata: Mapping[str, str] | None = None,
    ) -> None:
        """Create the file and write its header, so that bad paths fail here.

        Args:
            path: The .mcap file to create (an existing file is overwritten).
            chunk_flush_period_ns: Log-time interval between forced chunk flushes.
            chunk_size: Uncompressed size at which a chunk is finalised anyway.
            metadata: key/value text written as the MCAP metadata record :data:`FLIGHT_METADATA` right after
                the header (what was flown: vehicle and its hash, plant, rate), read back by
                ``bags.reader.read_metadata``.

        Raises:
            RecorderError: The path is unusable or the header cannot be written.
        """
        if chunk_flush_period_ns <= 0 or chunk_size <= 0:
            raise RecorderError(
                f"chunk_flush_period_ns and chunk_size must be positive, got {chunk_flush_period_ns} and {chunk_size}"
            )
        self._path = Path(path)
        parent = self._path.parent
        if self._path.is_dir():
            raise RecorderError(f"cannot record to {self._path}: it is a directory")
        if not parent.is_dir():
            raise RecorderError(f"cannot record to {self._path}: {parent} does not exist or is not a directory")
        if not os.access(parent, os.W_OK):
            raise RecorderError(f"cannot record to {self._path}: {parent} is not writable")
        try:
            self._stream: BinaryIO = open(self._path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecorderError(f"cannot create {self._path}: {exc.strerror}") from exc
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._flush_period_ns = chunk_flush_period_ns
        self._last_flush_ns: int | None = None
        self._schema_ids: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._counts: dict[str, int] = {}
        self._closed = False
        try:
            self._writer.start(profile="ros2", library=_LIBRARY)
            if metadata:
                self._writer.add_metadata(FLIGHT_METADATA, {str(k): str(v) for k, v in metadata.items()})
            # Flushing now makes a full disk or a broken filesystem fail at start-up.
            self._stream.flush()
        except OSError as exc:
            with suppress(OSError):
                # Its flush fails the same way; the descriptor is closed regardless.
                self._stream.close()
            raise RecorderError(f"cannot write to {self._path}: {exc.strerror}") from exc

    @property
    def path(self) -> Path:
        """The file being written."""
        return self._path

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, per registered topic (a copy)."""
        return dict(self._counts)

    def add_topic(
        self,
        topic: str,
        msg_type: str,
        offered_qos_profiles: str = DEFAULT_OFFERED_QOS,
        *,
        definition: str | None = None,
    ) -> None:
        """Register a topic (and its type's schema, once per type).

        Registering a topic again with the same type does nothing.

        Args:
            topic: Fully qualified topic name, e.g. ``/odom``.
            msg_type: ``pkg/msg/Type`` of the topic.
            offered_qos_profiles: YAML of the publishers' QoS (see ``offered_qos_yaml``).
            definition: the ros2msg schema text, for a type whose .msg files are not
                installed here (default: built by :func:`message_definition`).

        Raises:
            RecorderError: The topic is known with another type, the type's definition
                cannot be found, or the recorder is closed.
        """
        self._check_open()
        package, type_name = _split_type(msg_type)
        schema_name = f"{package}/msg/{type_name}"
        if topic in self._channels:
            known_type = self._channels[topic][1]
            if known_type != schema_name:
                raise RecorderError(f"topic {topic!r} is already recorded as {known_type}, not {schema_name}")
            return
        if schema_name not in self._schema_ids:
            definition = definition or message_definition(schema_name)
            self._schema_ids[schema_name] = self._call_writer(
                self._writer.register_schema, schema_name, "ros2msg", definition.encode()
            )
        channel_id = self._call_writer(
            self._writer.register_channel,
            topic,
            "cdr",
            self._schema_ids[schema_name],
            {"offered_qos_profiles": offered_qos_profiles},
        )
        self._channels[topic] = (channel_id, schema_name)
        self._counts[topic] = 0

    def write(self, topic: str, log_time_ns: int, data: bytes, publish_time_ns: int | None = None) -> None:
        """Append one serialized message.

        Args:
            topic: A topic registered with ``add_topic``.
            log_time_ns: Receive time; also drives the periodic chunk flush.
            data: The CDR bytes, encapsulation header included.
            publish_time_ns: Send time; defaults to ``log_time_ns``.

        Raises:
            RecorderError: Unknown topic, closed recorder, or the write failed.
        """
        self._check_open()
        if topic not in self._channels:
            raise RecorderError(f"topic {topic!r} was not added to {self._path}")
        sequence = self._counts[topic] + 1  # MCAP reserves 0 for "no sequence number".
        self._call_writer(
            self._writer.add_message,
            self._channels[topic][0],
            log_time_ns,
            data,
            log_time_ns if publish_time_ns is None else publish_time_ns,
            sequence,
        )
        self._counts[topic] = sequence
        if self._last_flush_ns is None:
            self._last_flush_ns = log_time_ns
        elif log_time_ns - self._last_flush_ns >= self._flush_period_ns:
            self._call_writer(self._writer.flush)
            self._last_flush_ns = log_time_ns

    def close(self) -> None:
        """Finish the file (indexes, summary, footer) and close it; idempotent.

        Raises:
            RecorderError: The file could not be finished (it is closed anyway).
        """
        if self._closed:
            return
        self._closed = True
        try:
            try:
                self._writer.finish()  # type: ignore[no-untyped-call]  # mcap's Writer.finish() is unannotated
            finally:
                self._stream.close()  # Flushes, so it can fail too (and still closes).
        except OSError as exc:
            raise RecorderError(f"cannot finish {self._path}: {exc.strerror}") from exc

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    def _check_open(self) -> None:
        if self._closed:
            raise RecorderError(f"recorder for {self._path} is closed")

    def _call_writer(self, method: Callable[..., _T], *args: object) -> _T:
        """Call a Writer method, reporting I/O errors (e.g. a full disk) with the file name."""
        try:
            return method(*args)
        except OSError as exc:
            raise RecorderError(f"cannot write to {self._path}: {exc.strerror}") from exc


class SimTimeMapper(Generic[_T]):
    """Gives each message the simulated time at which it was *published*.

    Marks are the (source timestamp, simulated time) of each ``/clock``
    message. A message published at wall time w belongs to the latest
    ``/clock`` published at or before w, whatever order the recorder happens
    to take topics in. Source timestamps come from one wall clock, this
    machine's, and ``/clock`` has one writer, whose samples arrive in order:
    once a ``/clock`` published after w has arrived, every earlier one has,
    and the answer is final. Until then the message waits (:meth:`place`
    returns None); :meth:`flush` places whatever waits, at the end.
    """

    def __init__(self, keep: int = 10_000) -> None:
        self._marks: list[tuple[int, int]] = []
        self._keep = keep
        self._waiting: list[tuple[int, _T]] = []

    def mark(self, source_ns: int, sim_ns: int) -> list[tuple[int, _T]]:
        """Record a /clock; returns the (simulated time, item) pairs it settles."""
        bisect.insort(self._marks, (source_ns, sim_ns))
        if len(self._marks) > 2 * self._keep:
            del self._marks[: -self._keep]
        settled = [(s, item) for s, item in self._waiting if s < source_ns]
        self._waiting = [(s, item) for s, item in self._waiting if s >= source_ns]
        return [(self.sim_time(s), item) for s, item in settled]

    def place(self, source_ns: int, item: _T) -> int | None:
        """Simulated time of a message published at ``source_ns``, or None while it must wait."""
        if self._marks and source_ns < self._marks[-1][0]:
            return self.sim_time(source_ns)
        self._waiting.append((source_ns, item))
        return None

    def sim_time(self, source_ns: int) -> int:
        """Simulated time of the latest mark published at or before ``source_ns`` (the first, before any)."""
        if not self._marks:
            return 0
        i = bisect.bisect_right(self._marks, (source_ns, 2**63))
        return self._marks[max(i - 1, 0)][1]

    def flush(self) -> list[tuple[int, _T]]:
        """Place every waiting item with the marks known now."""
        waiting, self._waiting = self._waiting, []
        return [(self.sim_time(s), item) for s, item in waiting]
