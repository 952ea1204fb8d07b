"""The controller node's outgoing messages, built from plain values: the predicted path and the tick's diagnostic.

Message construction only (no rclpy node, no publishing), so the node stays
an adapter and the layout of both messages is tested on its own. Point j of
the path is at the tick's stamp + j ``dt``, frame ``world``; the diagnostic
carries one status named ``nnmpc_controller`` whose hardware id is the
controller's name. The path is built as its CDR bytes (:func:`path_cdr`: what
rclpy's ``serialize_message`` gives for the ``nav_msgs/Path``, with zeros in the
alignment padding where rclpy leaves what its buffer held): a Python
``PoseStamped`` per point and rclpy's serialisation took about 0.2 ms a tick.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from struct import Struct
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from nnmpc_controller.nodes.controller_policy import path_points
from quad_common.cdr import CDR_LE, TIME_END_NS, cdr_struct, string_bytes
from quad_common.conversions import ns_to_stamp

__all__ = ["FRAME_ID", "STATUS_NAME", "diagnostic_msg", "path_cdr"]

FRAME_ID = "world"
STATUS_NAME = "nnmpc_controller"


_FRAME = string_bytes(FRAME_ID)


@lru_cache(maxsize=8)
def _path_layout(n_poses: int) -> Struct:
    """nav_msgs/Path of ``n_poses`` poses in :data:`FRAME_ID`: header, then each PoseStamped's header and pose."""
    header = [("i", 4, 1), ("I", 4, 1), ("I", 4, 1), ("s", 1, len(_FRAME))]  # stamp, frame_id
    return cdr_struct([*header, ("I", 4, 1), *([*header, ("d", 8, 7)] * n_poses)])  # poses: position, orientation


def path_cdr(t_ns: int, positions: Any, dt: float) -> bytes | None:
    """The predicted positions (n, 3) as a nav_msgs/Path's CDR bytes, point j stamped t + j ``dt``, level
    (orientation w = 1); None if they are not finite (n, 3), or if a stamp is beyond ``builtin_interfaces/Time``
    (int32 seconds: the path of a tick 2 s before that end). Stamps are ``ns_to_stamp``'s (seconds, nanoseconds)."""
    points = path_points(t_ns, positions, dt)
    if points is None or not all(0 <= stamp < TIME_END_NS for stamp in (t_ns, points[-1][0])):
        return None
    values: list[object] = [*divmod(int(t_ns), 1_000_000_000), len(_FRAME), _FRAME, len(points)]
    for stamp_ns, (x, y, z) in points:
        values += [*divmod(stamp_ns, 1_000_000_000), len(_FRAME), _FRAME, x, y, z, 0.0, 0.0, 0.0, 1.0]
    return CDR_LE + _path_layout(len(points)).pack(*values)


def diagnostic_msg(
    t_ns: int, level: bytes, message: str, hardware_id: str, values: Sequence[tuple[str, str]]
) -> DiagnosticArray:
    """One tick's diagnostic: a single status with the key/values of :func:`.controller_policy.diagnostic_values`."""
    diag = DiagnosticArray()
    ns_to_stamp(t_ns, diag.header.stamp)
    status = DiagnosticStatus(level=level, name=STATUS_NAME, message=message, hardware_id=hardware_id)
    status.values = [KeyValue(key=k, value=v) for k, v in values]
    diag.status = [status]
    return diag
