"""The controller node's outgoing messages, built from plain values: the predicted path and the tick's diagnostic.

Message construction only (no rclpy node, no publishing), so the node stays
an adapter and the layout of both messages is tested on its own. Point j of
the path is at the tick's stamp + j ``dt``, frame ``world``; the diagnostic
carries one status named ``nnmpc_controller`` whose hardware id is the
controller's name.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path

from nnmpc_controller.nodes.controller_policy import path_points
from quad_common.conversions import ns_to_stamp

__all__ = ["FRAME_ID", "STATUS_NAME", "diagnostic_msg", "path_msg"]

FRAME_ID = "world"
STATUS_NAME = "nnmpc_controller"


def path_msg(t_ns: int, positions: Any, dt: float) -> Path | None:
    """The predicted positions (n, 3) as a Path, point j stamped t + j ``dt``; None if they are not finite (n, 3)."""
    points = path_points(t_ns, positions, dt)
    if points is None:
        return None
    path = Path()
    ns_to_stamp(t_ns, path.header.stamp)
    path.header.frame_id = FRAME_ID
    for stamp_ns, (x, y, z) in points:
        pose = PoseStamped()
        ns_to_stamp(stamp_ns, pose.header.stamp)
        pose.header.frame_id = FRAME_ID
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = x, y, z
        pose.pose.orientation.w = 1.0
        path.poses.append(pose)
    return path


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
