"""The reference horizon straight to and from its CDR bytes: ``trajectory_msgs/MultiDOFJointTrajectory`` (no rclpy).

The same message as :func:`quad_common.horizon.horizon_to_msg` builds and
:func:`quad_common.horizon.msg_to_horizon` reads, without a Python object per
point: rclpy's ``serialize_message`` of a 21-point horizon cost about 0.35 ms
and ``deserialize_message`` plus the decoding about 1.5 ms on the project's
2-core machine, every tick, on the lockstep loop's critical path.

- :func:`horizon_to_cdr` packs the points into the bytes ``serialize_message``
  gives for ``horizon_to_msg`` of them (byte for byte, tested), with one
  ``struct`` format per layout; a publisher sends them as they are.
- :func:`cdr_to_horizon` walks the bytes of any such message, whatever
  publisher made it, and validates as ``msg_to_horizon`` does, with the same
  errors (:class:`~quad_common.errors.HorizonError` naming the defect), plus
  one for bytes that are not a whole message.

The encoding is ROS 2's: a 4-byte encapsulation header (``00 01``: CDR,
little endian), then the fields in order, each aligned to its size counted
from the end of that header.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from functools import lru_cache
from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from quad_common.cdr import CDR_LE, TIME_END_NS, CdrReader, cdr_struct, string_bytes
from quad_common.errors import HorizonError
from quad_common.horizon import Horizon, HorizonPoint, validate_horizon

__all__ = ["cdr_to_horizon", "horizon_to_cdr"]

_TIME = struct.Struct("<iI")
_TRANSFORM = struct.Struct("<7d")


@lru_cache(maxsize=16)
def _layout(n_points: int, frame_id: str, joint: str) -> struct.Struct:
    """The struct format of a horizon of ``n_points`` with one transform, velocity and acceleration each."""
    head = [("i", 4, 1), ("I", 4, 1)]  # stamp
    head += [("I", 4, 1), ("s", 1, len(string_bytes(frame_id)))]  # frame_id
    head += [("I", 4, 1), ("I", 4, 1), ("s", 1, len(string_bytes(joint)))]  # joint_names: one
    head += [("I", 4, 1)]  # the number of points
    point = [("I", 4, 1), ("d", 8, 7)]  # one transform: translation, rotation
    point += [("I", 4, 1), ("d", 8, 6), ("I", 4, 1), ("d", 8, 6)]  # one velocity, one acceleration: linear, angular
    point += [("i", 4, 1), ("I", 4, 1)]  # time_from_start
    return cdr_struct(head + point * n_points)


def horizon_to_cdr(points: Sequence[HorizonPoint], t_ns: int, dt: float, frame_id: str = "world") -> bytes:
    """The CDR bytes of ``horizon_to_msg(points, t_ns, dt, frame_id)``, without building the message.

    The points' values go into one (n, 24) array, as :func:`cdr_to_horizon` reads them back, and from there
    into the one ``struct`` call, the counts and times as ints: the same bytes as a list built point by point,
    2.3-2.6x faster (21 points: 48 against 109 us, 51 points: 102 against 263 us, 2026-12-25).

    Raises HorizonError for a stamp beyond ``builtin_interfaces/Time`` (seconds in int32).
    """
    joint = "base_link"
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    if not -TIME_END_NS <= int(t_ns) < TIME_END_NS:
        raise HorizonError(f"reference stamp t = {sec} s: beyond a ROS time stamp (int32 seconds)")
    n = len(points)
    frame, joint_bytes = string_bytes(frame_id), string_bytes(joint)
    head = (sec, nanosec, len(frame), frame, 1, len(joint_bytes), joint_bytes, n)
    if n == 0:
        return CDR_LE + _layout(0, frame_id, joint).pack(*head)
    rows = np.zeros((n, 24))  # per point: 1, transform (7), 1, velocity twist (6), 1, acceleration twist (6), time
    rows[:, 1:4] = _vectors(points, "position")
    half_yaws = [float(p.yaw) / 2 for p in points]
    rows[:, 6] = [math.sin(h) for h in half_yaws]  # the rotation about z: x = y = 0
    rows[:, 7] = [math.cos(h) for h in half_yaws]
    rows[:, 9:12] = _vectors(points, "velocity")
    rows[:, 14] = [float(p.yaw_rate) for p in points]
    rows[:, 16:19] = _vectors(points, "acceleration")
    values = rows.astype(object)
    values[:, [0, 8, 15]] = 1  # one transform, one velocity, one acceleration
    values[:, 22:24] = _times_from_start(n, dt)
    return CDR_LE + _layout(n, frame_id, joint).pack(*head, *values.ravel().tolist())


def _vectors(points: Sequence[HorizonPoint], name: str) -> NDArray[np.float64]:
    """The points' ``name`` (position, velocity or acceleration) as an (n, 3) array; ValueError naming the field
    for any other shape (numpy would otherwise spread a 1-vector over all three)."""
    why = f"reference point {name}s must have 3 components each"
    try:
        out = np.array(cast("ArrayLike", [getattr(p, name) for p in points]), dtype=float)
    except ValueError as exc:  # of different lengths
        raise ValueError(f"{why} ({exc})") from None
    if out.shape != (len(points), 3):
        raise ValueError(f"{why} (got an array of shape {out.shape})")
    return out


@lru_cache(maxsize=16)
def _times_from_start(n: int, dt: float) -> list[tuple[int, int]]:
    """Each point's time_from_start as (sec, nanosec)."""
    return [divmod(round(j * dt * 1e9), 1_000_000_000) for j in range(n)]


def cdr_to_horizon(data: bytes) -> Horizon:
    """Decode and validate the CDR bytes of a reference message, as ``msg_to_horizon`` does the message."""
    cur = CdrReader(data, "reference message", HorizonError)
    sec, nanosec = cur.take(_TIME, 4)
    frame_id = cur.string()
    joints = [cur.string() for _ in range(cur.count())]
    n = cur.count()
    if n == 0:
        raise HorizonError("reference horizon is empty")
    points = _fixed_points(cur, n, frame_id, joints)
    if points is None:
        points = _walk_points(cur, n)
    return validate_horizon(sec * 1_000_000_000 + nanosec, *points)


_Points = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]


def _fixed_points(cur: CdrReader, n: int, frame_id: str, joints: list[str]) -> _Points | None:
    """(positions, quaternions, velocities, accelerations, times from start) by one unpack, when the bytes
    have :func:`horizon_to_cdr`'s layout (one transform, velocity and acceleration per point); else None."""
    if len(joints) != 1:
        return None
    layout = _layout(n, frame_id, joints[0])
    if layout.size != len(cur.buf):
        return None
    rows = np.array(layout.unpack_from(cur.buf, 0)[8:], dtype=np.float64).reshape(n, 24)
    if not (np.all(rows[:, 0] == 1) and np.all(rows[:, 8] == 1) and np.all(rows[:, 15] == 1)):
        return None
    t_from = rows[:, 22] + 1e-9 * rows[:, 23]
    return rows[:, 1:4].copy(), rows[:, 4:8].copy(), rows[:, 9:12].copy(), rows[:, 16:19].copy(), t_from


def _walk_points(cur: CdrReader, n: int) -> _Points:
    """The points of any layout, field by field."""
    pos, quat, vel, acc, t_from = np.zeros((n, 3)), np.zeros((n, 4)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)
    for j in range(n):
        n_tf = cur.count()
        if n_tf != 1:
            raise HorizonError(f"reference point {j} has {n_tf} transforms, expected 1")
        tf = cur.take(_TRANSFORM, 8)
        pos[j], quat[j] = tf[0:3], tf[3:7]
        for out in (vel, acc):
            n_twist = cur.count()
            if n_twist:
                out[j] = cur.take(struct.Struct(f"<{6 * n_twist}d"), 8)[0:3]  # the first twist's linear part
        sec_j, nanosec_j = cur.take(_TIME, 4)
        t_from[j] = sec_j + 1e-9 * nanosec_j
    return pos, quat, vel, acc, t_from
