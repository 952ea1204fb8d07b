"""State <-> message conversions shared by the simulator, controllers and bag reader.

Frames per REP 103/105: pose of ``base_link`` in ``world`` (ENU); the twist of
``nav_msgs/Odometry`` is expressed in the child frame (body, FLU). The
project's 12-state keeps the world-frame velocity, so conversions rotate it.
No rclpy here: message classes only.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from quad_common.dynamics import N_STATE, rotation_matrix
from quad_common.errors import ConfigError

if TYPE_CHECKING:
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Float64MultiArray

__all__ = [
    "COMMAND_LABEL",
    "COMMAND_LABELS",
    "command_stamp_ns",
    "command_to_msg",
    "euler_from_quaternion",
    "flight_bound_violation",
    "ns_to_stamp",
    "odometry_to_state",
    "quaternion_from_euler",
    "stamp_to_ns",
    "state_to_odometry",
]

# /quad/rotor_cmd is a std_msgs/Float64MultiArray, which has no header: the tick
# a command answers travels in its dimension label, "<COMMAND_LABEL>;tick_stamp_ns=<ns>".
COMMAND_LABEL = "rotor_u_sq_rad2_s2"  # u = omega^2, the paper's
COMMAND_LABELS = {"omega_squared": COMMAND_LABEL, "thrust": "rotor_thrust_n"}  # by QuadParams.input_quantity
_STAMP_KEY = ";tick_stamp_ns="


def quaternion_from_euler(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles (rad) -> unit quaternion (x, y, z, w)."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def euler_from_quaternion(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    """Quaternion (x, y, z, w), normalised here -> ZYX Euler angles (phi, theta, psi) in rad."""
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm) or norm == 0.0:
        raise ConfigError(f"quaternion ({x}, {y}, {z}, {w}) has no orientation (norm {norm})")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return phi, theta, psi


def stamp_to_ns(stamp: object) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)  # type: ignore[attr-defined]


def ns_to_stamp(t_ns: int, stamp: object) -> object:
    """Fill a builtin_interfaces/Time in place from integer nanoseconds and return it."""
    stamp.sec, stamp.nanosec = divmod(int(t_ns), 1_000_000_000)  # type: ignore[attr-defined]
    return stamp


def state_to_odometry(
    state: ArrayLike, t_ns: int, *, frame_id: str = "world", child_frame_id: str = "base_link"
) -> Odometry:
    """12-state -> nav_msgs/Odometry (twist in the body frame, REP 105)."""
    from nav_msgs.msg import Odometry

    s = np.asarray(state, dtype=float)
    msg = Odometry()
    ns_to_stamp(t_ns, msg.header.stamp)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    pos = msg.pose.pose.position
    pos.x, pos.y, pos.z = float(s[0]), float(s[1]), float(s[2])
    q = msg.pose.pose.orientation
    q.x, q.y, q.z, q.w = quaternion_from_euler(float(s[3]), float(s[4]), float(s[5]))
    v_body = rotation_matrix(s[3], s[4], s[5]).T @ s[6:9]
    lin = msg.twist.twist.linear
    lin.x, lin.y, lin.z = float(v_body[0]), float(v_body[1]), float(v_body[2])
    ang = msg.twist.twist.angular
    ang.x, ang.y, ang.z = float(s[9]), float(s[10]), float(s[11])
    return msg


# Finite values that no flight can have are refused too, in odometry and references (the
# controller's arithmetic overflows on them long before they could be flown).
MAX_POSITION = 1e6  # m
MAX_VELOCITY = 1e3  # m/s
MAX_RATE = 1e3  # rad/s


def flight_bound_violation(checks: tuple[tuple[str, ArrayLike, float, str], ...]) -> str | None:
    """The first ``(name, values, bound, unit)`` whose largest magnitude exceeds its bound, described; else None."""
    for what, values, bound, unit in checks:
        worst = float(np.abs(np.asarray(values, dtype=float)).max())
        if worst > bound:
            return f"{what} {worst:.3g} {unit} is beyond +-{bound:g} {unit}: not a flight"
    return None


def odometry_to_state(msg: object) -> NDArray[np.float64]:
    """nav_msgs/Odometry -> 12-state (world velocity, yaw in (-pi, pi]).

    Raises ValueError if non-finite or beyond any flight (MAX_POSITION, MAX_VELOCITY, MAX_RATE).
    """
    pose = msg.pose.pose  # type: ignore[attr-defined]
    twist = msg.twist.twist  # type: ignore[attr-defined]
    q = pose.orientation
    phi, theta, psi = euler_from_quaternion(q.x, q.y, q.z, q.w)
    v_body = np.array([twist.linear.x, twist.linear.y, twist.linear.z], dtype=float)
    s = np.empty(N_STATE)
    s[0:3] = (pose.position.x, pose.position.y, pose.position.z)
    s[3:6] = (phi, theta, psi)
    s[6:9] = rotation_matrix(phi, theta, psi) @ v_body
    s[9:12] = (twist.angular.x, twist.angular.y, twist.angular.z)
    if not np.all(np.isfinite(s)):
        raise ConfigError("odometry contains non-finite values")
    why = flight_bound_violation(
        (
            ("position", s[0:3], MAX_POSITION, "m"),
            ("velocity", s[6:9], MAX_VELOCITY, "m/s"),
            ("body rate", s[9:12], MAX_RATE, "rad/s"),
        )
    )
    if why:
        raise ConfigError(f"odometry {why}")
    return s


def command_to_msg(u: ArrayLike, t_ns: int, input_quantity: str = "omega_squared") -> Float64MultiArray:
    """Rotor inputs (4,) answering the odometry stamped ``t_ns`` -> std_msgs/Float64MultiArray.

    The label names the input quantity (:data:`COMMAND_LABELS`: omega^2 or rotor thrust in N) and the tick.
    """
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    label = COMMAND_LABELS[input_quantity]
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=f"{label}{_STAMP_KEY}{int(t_ns)}", size=4, stride=4)]
    msg.data = [float(v) for v in np.asarray(u, dtype=float).reshape(-1)]
    return msg


def command_stamp_ns(msg: object) -> int | None:
    """The tick stamp a rotor command carries, or None for an untagged command (e.g. ``ros2 topic pub``)."""
    dims = msg.layout.dim  # type: ignore[attr-defined]
    if not dims:
        return None
    _, sep, value = dims[0].label.partition(_STAMP_KEY)
    return int(value) if sep and value.isdigit() else None
