"""The scene's CDR by hand: ``visualization_msgs/msg/MarkerArray`` written, ``nav_msgs/msg/Odometry`` and
``nav_msgs/msg/Path`` read, byte for byte as rosbags' Jazzy type store does it, in a fraction of its time.

The recorder paints a scene every 0.1 s of simulated time, so at 10 Hz every tick, and in a composed flight
in the loop's own thread. With rosbags' generated code the scene took 0.75 ms a tick on the project's 2-core
machine, half of it the MarkerArray's serialization (about 1200 ``pack_into`` calls) and a quarter the two
decodes (issue "Speed"). Here a marker is a handful of ``struct`` calls and its points one.

The layout is ROS 2's CDR (:mod:`quad_common.cdr`): a field is aligned to its size counted from the end of
the 4-byte encapsulation header, padding is zero bytes, a string is its length with the NUL, its UTF-8 bytes
and the NUL, a sequence its uint32 count and then its elements. The tests hold every function to rosbags'
own bytes and values on random messages (``tests/nnmpc_controller/viz/test_scene_cdr.py``).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from itertools import chain
from operator import attrgetter
from typing import Any

from quad_common.cdr import CDR_LE, CdrReader
from quad_common.errors import NnmpcError

__all__ = ["MarkerArrayCdr", "SceneCdrError", "marker_array_cdr", "odometry_pose", "path_positions"]

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time and /Duration: int32 sec, uint32 nanosec
_ID_TYPE_ACTION = struct.Struct("<iii")
_POSE_SCALE = struct.Struct("<10d")  # Pose (position, orientation xyzw), then the Vector3 scale
_RGBA = struct.Struct("<4f")
_POSE = struct.Struct("<7d")
# The fields of the flat messages in a Marker's sequences: Point, ColorRGBA, UVCoordinate.
_GETTERS = {fields: attrgetter(*fields.split()) for fields in ("x y z", "r g b a", "u v")}


class SceneCdrError(NnmpcError, ValueError):
    """A message's bytes are not the CDR of the type they were read as (truncated, a count past the end)."""


class _Writer:
    """A growing CDR payload; offsets count from the end of the encapsulation header."""

    __slots__ = ("buf", "stamps")

    def __init__(self, buf: bytes = CDR_LE) -> None:
        self.buf = bytearray(buf)
        self.stamps: list[int] = []  # where each header's stamp was written

    def align(self, size: int) -> None:
        pad = -(len(self.buf) - 4) % size
        if pad:
            self.buf += bytes(pad)

    def pack(self, fmt: struct.Struct, size: int, *values: Any) -> None:
        self.align(size)
        self.buf += fmt.pack(*values)

    def string(self, text: str) -> None:
        data = text.encode()
        self.pack(_U32, 4, len(data) + 1)
        self.buf += data
        self.buf.append(0)

    def octets(self, data: Any) -> None:
        """A ``uint8[]``: rosbags holds it as a numpy array (``bytes`` and lists are taken too)."""
        raw = data.tobytes() if hasattr(data, "tobytes") else bytes(data)
        self.pack(_U32, 4, len(raw))
        self.buf += raw

    def header(self, header: Any) -> None:
        self.align(4)
        self.stamps.append(len(self.buf))
        self.buf += _STAMP.pack(header.stamp.sec, header.stamp.nanosec)
        self.string(header.frame_id)

    def sequence(self, items: Sequence[Any], fields: str, size: int) -> None:
        """A sequence of flat messages whose fields ``fields`` (attribute names) all have ``size`` bytes."""
        self.pack(_U32, 4, len(items))
        if not items:
            return
        self.align(size)
        code = "d" if size == 8 else "f"
        flat = list(chain.from_iterable(map(_GETTERS[fields], items)))
        self.buf += struct.pack(f"<{len(flat)}{code}", *flat)


def _marker(w: _Writer, m: Any) -> None:
    w.header(m.header)
    w.string(m.ns)
    w.pack(_ID_TYPE_ACTION, 4, m.id, m.type, m.action)
    p, q, s = m.pose.position, m.pose.orientation, m.scale
    w.pack(_POSE_SCALE, 8, p.x, p.y, p.z, q.x, q.y, q.z, q.w, s.x, s.y, s.z)
    c = m.color
    w.pack(_RGBA, 4, c.r, c.g, c.b, c.a)
    w.pack(_STAMP, 4, m.lifetime.sec, m.lifetime.nanosec)
    w.buf.append(1 if m.frame_locked else 0)
    w.sequence(m.points, "x y z", 8)
    w.sequence(m.colors, "r g b a", 4)
    w.string(m.texture_resource)
    w.header(m.texture.header)
    w.string(m.texture.format)
    w.octets(m.texture.data)
    w.sequence(m.uv_coordinates, "u v", 4)
    w.string(m.text)
    w.string(m.mesh_resource)
    w.string(m.mesh_file.filename)
    w.octets(m.mesh_file.data)
    w.buf.append(1 if m.mesh_use_embedded_materials else 0)


def marker_array_cdr(markers: Sequence[Any]) -> bytes:
    """The CDR bytes of a ``visualization_msgs/msg/MarkerArray`` of ``markers`` (rosbags Jazzy Marker objects,
    or any objects with their attributes): what ``typestore.serialize_cdr(array, SCENE_TYPE)`` returns."""
    w = _Writer()
    w.pack(_U32, 4, len(markers))
    for m in markers:
        _marker(w, m)
    return bytes(w.buf)


class MarkerArrayCdr:
    """:func:`marker_array_cdr` for arrays whose first markers (``fixed``) change only in their headers' stamps,
    all set to one stamp: those are written once per ``key`` (what else may change in them: the painter's body
    frame), then only their stamps are patched; the markers after them are written in full every time."""

    def __init__(self, fixed: Sequence[Any]) -> None:
        self._fixed = list(fixed)
        self._key: object = None
        self._prefix = b""
        self._stamps: tuple[int, ...] = ()
        self._n_rest = -1

    def cdr(self, sec: int, nanosec: int, rest: Sequence[Any], key: object) -> bytes:
        """The array of the fixed markers, their headers stamped (sec, nanosec), then ``rest``."""
        if key != self._key or len(rest) != self._n_rest:
            w = _Writer()
            w.pack(_U32, 4, len(self._fixed) + len(rest))
            for m in self._fixed:
                _marker(w, m)
            self._prefix, self._stamps = bytes(w.buf), tuple(w.stamps)
            self._key, self._n_rest = key, len(rest)
        w = _Writer(self._prefix)
        buf = w.buf
        for at in self._stamps:
            _STAMP.pack_into(buf, at, sec, nanosec)
        for m in rest:
            _marker(w, m)
        return bytes(buf)


def odometry_pose(data: bytes) -> tuple[int, int, str, tuple[float, ...]]:
    """A serialized ``nav_msgs/msg/Odometry``'s stamp (sec, nanosec), child frame and pose (x, y, z, qx, qy,
    qz, qw). What follows the pose (its covariance, the twist) is not read.

    Raises:
        SceneCdrError: the bytes end before the pose, or a string runs past them.
    """
    r = CdrReader(data, "nav_msgs/msg/Odometry", SceneCdrError)
    sec, nanosec = r.take(_STAMP, 4)
    r.string()  # the frame
    child = r.string()
    return sec, nanosec, child, r.take(_POSE, 8)


def path_positions(data: bytes) -> list[tuple[float, float, float]]:
    """A serialized ``nav_msgs/msg/Path``'s pose positions, in order.

    Raises:
        SceneCdrError: the bytes end before the last pose, or a string runs past them.
    """
    r = CdrReader(data, "nav_msgs/msg/Path", SceneCdrError)
    r.take(_STAMP, 4)
    r.string()  # the frame
    (n,) = r.take(_U32, 4)
    if n * 64 > len(data):  # a PoseStamped takes at least 64 bytes: a count no buffer of this size holds
        raise SceneCdrError(f"nav_msgs/msg/Path: {n} poses in {len(data)} bytes")
    positions = []
    for _ in range(n):
        r.take(_STAMP, 4)
        r.string()
        pose = r.take(_POSE, 8)
        positions.append(pose[:3])
    return positions
