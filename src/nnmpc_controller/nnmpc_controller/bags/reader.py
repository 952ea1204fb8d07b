"""The project's bag reader: an MCAP flight recording -> the one :class:`~nnmpc_controller.flight.Flight` record.

Odometry becomes the DESIGN.md 12-state (world-frame velocity, unwrapped
yaw); the reference is the first point of each horizon; rotor commands are
aligned to the tick whose odometry they answer (same log time). Reads
unfinalised bags (a recorder that was killed) up to the last complete chunk.
No rclpy here.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nnmpc_controller.errors import BagReadError
from nnmpc_controller.flight import Flight

__all__ = [
    "BagReadError",
    "iter_records",
    "read_flight",
    "read_messages",
    "read_metadata",
    "read_raw_messages",
    "recover_bag",
]


# What a Flight is made of; the other topics of a bag (the scene, /tf, the predicted path) are only counted.
FLIGHT_TOPICS = {"/quad/odom", "/quad/rotor_cmd", "/quad/reference", "/nnmpc/diagnostics", "/quad/sim_status"}


def read_messages(path: Path | str, topics: set[str] | None = None) -> Iterator[tuple[str, int, Any]]:
    """Yield (topic, log_time_ns, decoded message) in file order, tolerant of a truncated file.

    File order, not log-time order: sorting would need the whole file first,
    and a file cut short by a killed recorder has to be read as far as it goes.
    Everything before the first incomplete record is yielded; a file that is
    not MCAP at all, or is corrupt before its end, raises BagReadError.
    """
    for topic, _type, log_time, decoded in _records(Path(path), topics, decode=True):
        yield topic, log_time, decoded


def read_raw_messages(path: Path | str, topics: set[str] | None = None) -> Iterator[tuple[str, str, int, bytes]]:
    """Yield (topic, message type, log_time_ns, CDR bytes) in file order, as :func:`read_messages`."""
    yield from _records(Path(path), topics, decode=False)


def _records(path: Path, topics: set[str] | None, *, decode: bool | set[str]) -> Iterator[tuple[str, str, int, Any]]:
    """(topic, type, log time, message) of ``topics`` (all: None); the message decoded when ``decode`` is
    True or names its topic, else its CDR bytes (decoding is most of a bag's read time: only what is used)."""
    from mcap.reader import NonSeekingReader
    from mcap_ros2.decoder import DecoderFactory

    size_at_open = _check_bag_file(path)
    selected = sorted(topics) if topics else None
    factory = DecoderFactory()
    decoders: dict[int, Any] = {}
    with path.open("rb") as stream:
        reader = NonSeekingReader(stream, validate_crcs=True)
        try:
            for schema, channel, message in reader.iter_messages(topics=selected, log_time_order=False):
                data: Any = message.data
                if decode is True or (decode and channel.topic in decode):
                    decoder = decoders.get(channel.id)
                    if decoder is None:
                        decoder = decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                    if decoder is None:
                        raise BagReadError(f"{path}: no decoder for topic {channel.topic} ({channel.message_encoding})")
                    data = decoder(message.data)
                yield channel.topic, schema.name if schema else "", message.log_time, data
        except BagReadError:
            raise
        except Exception as exc:
            _raise_unless_truncated(path, stream.tell(), size_at_open, exc)


def iter_records(path: Path | str) -> Iterator[Any]:
    """Every MCAP record of the file in file order, chunks opened (their messages yielded one by one).

    As tolerant of a truncated file as :func:`read_messages`: a killed recorder's partial last record
    ends the iteration; corruption before the end raises BagReadError. The summary section, where the
    file has one, repeats its schemas and channels.
    """
    from mcap.stream_reader import StreamReader

    path = Path(path)
    size_at_open = _check_bag_file(path)
    with path.open("rb") as stream:
        try:
            yield from StreamReader(stream, validate_crcs=True).records
        except Exception as exc:
            _raise_unless_truncated(path, stream.tell(), size_at_open, exc)


def read_metadata(path: Path | str, name: str = "nnmpc_flight") -> dict[str, str]:
    """The bag's metadata record ``name`` (what the flight flew: vehicle, its hash, plant, rate); {} if none.

    The recorder writes it right after the header, so only the records before the first chunk are read
    (cheap, and a truncated bag still has it).
    """
    from mcap.exceptions import McapError
    from mcap.records import Chunk, Message, Metadata
    from mcap.stream_reader import StreamReader

    path = Path(path)
    _check_bag_file(path)
    with path.open("rb") as stream:
        try:
            for record in StreamReader(stream, skip_magic=False).records:
                if isinstance(record, Metadata) and record.name == name:
                    return dict(record.metadata)
                if isinstance(record, (Chunk, Message)):
                    break
        except (McapError, EOFError, ValueError, struct.error) as exc:
            raise BagReadError(f"{path}: unreadable before its first chunk ({exc})") from exc
    return {}


def _check_bag_file(path: Path) -> int:
    """Raise BagReadError naming ``path`` unless it is a non-empty MCAP file; returns its size now."""
    if not path.is_file():
        raise BagReadError(f"{path}: no such bag file")
    size = path.stat().st_size
    if size == 0:
        raise BagReadError(f"{path}: empty file, not an MCAP bag")
    if not _starts_with_magic(path):
        raise BagReadError(f"{path}: not an MCAP file (bad magic)")
    return size


def _raise_unless_truncated(path: Path, position: int, size_at_open: int, exc: Exception) -> None:
    """A reader failure at the end of the file is a killed recorder's partial record: what came
    before is complete. Failing before the end (as it was when we opened it, for a bag still
    being written) is corruption."""
    if position < size_at_open:
        raise BagReadError(f"{path}: corrupt at byte {position} of {size_at_open} ({exc!r})") from exc


def _starts_with_magic(path: Path) -> bool:
    with path.open("rb") as f:
        return f.read(8) == b"\x89MCAP0\r\n"


def read_flight(path: Path | str) -> Flight:
    """Read one flight bag into per-tick arrays, named by its path.

    ``fallback_levels`` is the NNMPC's ``fallback_level`` diagnostic where the
    diagnostics carry it (NaN on the ticks they do not), else None.
    """
    from quad_common.conversions import command_stamp_ns, odometry_to_state, stamp_to_ns
    from quad_common.horizon_cdr import cdr_to_horizon

    path = Path(path)
    counts: dict[str, int] = {}
    odom: dict[int, NDArray[np.float64]] = {}
    cmds: dict[int, NDArray[np.float64]] = {}
    refs: dict[int, tuple[NDArray[np.float64], float]] = {}
    diags: dict[int, dict[str, float]] = {}
    sim_status: dict[str, float] = {}
    unusable = 0
    decoded = FLIGHT_TOPICS - {"/quad/reference"}
    for topic, _type, t_ns, msg in _records(path, None, decode=decoded):  # every topic counted, these decoded
        counts[topic] = counts.get(topic, 0) + 1
        try:
            if topic == "/quad/odom":
                odom[stamp_to_ns(msg.header.stamp)] = odometry_to_state(msg)
            elif topic == "/quad/rotor_cmd":
                stamp = command_stamp_ns(msg)
                cmds[t_ns if stamp is None else stamp] = np.asarray(msg.data, dtype=float)
            elif topic == "/quad/reference":  # taken as CDR bytes: the message decoder is slow on 21 points
                h = cdr_to_horizon(msg)
                refs[h.stamp_ns] = (h.position[0], float(h.yaw[0]))
            elif topic == "/nnmpc/diagnostics" and msg.status:
                diags[stamp_to_ns(msg.header.stamp)] = _numeric_values(msg.status[0])
            elif topic == "/quad/sim_status" and msg.status:  # the last one is the whole flight's account
                sim_status = _numeric_values(msg.status[0])
        except ValueError:  # NaN odometry, a malformed horizon: recorded, but not a usable sample
            unusable += 1
    if not odom:
        raise BagReadError(f"{path}: no usable /quad/odom messages")
    ticks = sorted(odom)
    states = np.array([odom[t] for t in ticks])
    states[:, 5] = np.unwrap(states[:, 5])
    nan3, nan4 = np.full(3, np.nan), np.full(4, np.nan)
    names = sorted({k for d in diags.values() for k in d})
    diagnostics = {k: np.array([diags.get(t, {}).get(k, np.nan) for t in ticks]) for k in names}
    return Flight(
        t=np.array(ticks) * 1e-9,
        states=states,
        commands=np.array([cmds.get(t, nan4) for t in ticks]),
        reference=np.array([refs.get(t, (nan3, np.nan))[0] for t in ticks]),
        reference_yaw=np.array([refs.get(t, (nan3, np.nan))[1] for t in ticks]),
        fallback_levels=diagnostics.get("fallback_level"),
        diagnostics=diagnostics,
        counts=counts,
        unusable=unusable,
        name=str(path),
        meta=read_metadata(path),
        sim_status=sim_status,
    )


def _numeric_values(status: object) -> dict[str, float]:
    """A DiagnosticStatus as numbers: its level and every value that parses as a float."""
    level = status.level  # type: ignore[attr-defined]
    out = {"level": float(level[0] if isinstance(level, (bytes, bytearray)) else level)}
    for kv in status.values:  # type: ignore[attr-defined]
        try:
            out[kv.key] = float(kv.value)
        except ValueError:
            continue
    return out


def recover_bag(src: Path | str, dst: Path | str) -> dict[str, int]:
    """Rewrite what is readable of ``src`` (e.g. a killed recorder's file) as a finished MCAP at ``dst``.

    Schemas, channels (with their metadata) and messages are copied as they
    are, so tools that need the summary section (rosbags) open the result.
    Returns the messages copied per topic.
    """
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, Writer

    src, dst = Path(src), Path(dst)
    size_at_open = _check_bag_file(src)
    counts: dict[str, int] = {}
    with src.open("rb") as stream, dst.open("wb") as out:
        writer = Writer(out, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="nnmpc_controller.bags.reader.recover_bag")
        schemas: dict[int, int] = {}
        channels: dict[int, tuple[int, str]] = {}
        try:
            for record in StreamReader(stream, validate_crcs=True).records:
                if isinstance(record, Schema):
                    schemas[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                elif isinstance(record, Channel) and record.schema_id in schemas:
                    channels[record.id] = (
                        writer.register_channel(
                            record.topic, record.message_encoding, schemas[record.schema_id], record.metadata
                        ),
                        record.topic,
                    )
                elif isinstance(record, Message) and record.channel_id in channels:
                    new_id, topic = channels[record.channel_id]
                    writer.add_message(new_id, record.log_time, record.data, record.publish_time, record.sequence)
                    counts[topic] = counts.get(topic, 0) + 1
        except Exception as exc:
            try:
                _raise_unless_truncated(src, stream.tell(), size_at_open, exc)
            except BagReadError:
                out.close()
                dst.unlink()  # no half-copied file left behind for a corrupt source
                raise
        writer.finish()  # type: ignore[no-untyped-call]  # mcap's Writer.finish() is unannotated
    return counts
