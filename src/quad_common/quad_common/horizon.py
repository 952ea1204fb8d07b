"""Reference horizon <-> trajectory_msgs/MultiDOFJointTrajectory (no rclpy).

Layout: one joint, ``base_link``; point j is at ``time_from_start = j * dt``
after ``header.stamp``; transform = position and yaw (as a quaternion),
velocity.linear / acceleration.linear in the world frame, velocity.angular.z
is the yaw rate.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from quad_common.conversions import MAX_POSITION, MAX_VELOCITY, flight_bound_violation
from quad_common.errors import HorizonError

if TYPE_CHECKING:
    from trajectory_msgs.msg import MultiDOFJointTrajectory

__all__ = ["Horizon", "HorizonError", "HorizonPoint", "horizon_to_msg", "msg_to_horizon", "validate_horizon"]


MAX_ACCELERATION = 1e4  # m/s^2: with quad_common.conversions' MAX_POSITION and MAX_VELOCITY, the bounds of any flight


class HorizonPoint(Protocol):
    """One sampled reference point (``traj_gen.TrajectoryPoint`` is one): world-frame p, v, a and yaw."""

    @property
    def position(self) -> Iterable[float]: ...
    @property
    def velocity(self) -> Iterable[float]: ...
    @property
    def acceleration(self) -> Iterable[float]: ...
    @property
    def yaw(self) -> float: ...
    @property
    def yaw_rate(self) -> float: ...


class Horizon(NamedTuple):
    """A decoded reference horizon: arrays of shape (n, 3) and (n,)."""

    stamp_ns: int
    dt: float
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    yaw: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.position.shape[0])

    def shifted(self, t_ns: int) -> Horizon:
        """The horizon as seen from a later time: drop the points already in the past (keeps >= 1)."""
        steps = round((t_ns - self.stamp_ns) * 1e-9 / self.dt) if self.dt > 0 else 0
        steps = max(0, min(steps, len(self) - 1))
        if steps == 0:
            return self
        cut = slice(steps, None)

        def pad(a: NDArray[np.float64]) -> NDArray[np.float64]:
            return np.concatenate([a[cut], np.repeat(a[-1:], steps, axis=0)])

        return Horizon(
            self.stamp_ns + round(steps * self.dt * 1e9),
            self.dt,
            pad(self.position),
            pad(self.velocity),
            pad(self.acceleration),
            pad(self.yaw),
        )


def horizon_to_msg(
    points: Sequence[HorizonPoint], t_ns: int, dt: float, frame_id: str = "world"
) -> MultiDOFJointTrajectory:
    """Build the message for ``points`` sampled ``dt`` apart from ``t_ns``."""
    from geometry_msgs.msg import Transform, Twist
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    msg = MultiDOFJointTrajectory()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
    msg.header.frame_id = frame_id
    msg.joint_names = ["base_link"]
    for j, point in enumerate(points):
        out = MultiDOFJointTrajectoryPoint()
        tf = Transform()
        tf.translation.x, tf.translation.y, tf.translation.z = (float(v) for v in point.position)
        tf.rotation.z, tf.rotation.w = math.sin(point.yaw / 2), math.cos(point.yaw / 2)
        vel, acc = Twist(), Twist()
        vel.linear.x, vel.linear.y, vel.linear.z = (float(v) for v in point.velocity)
        vel.angular.z = float(point.yaw_rate)
        acc.linear.x, acc.linear.y, acc.linear.z = (float(v) for v in point.acceleration)
        out.transforms, out.velocities, out.accelerations = [tf], [vel], [acc]
        out.time_from_start.sec, out.time_from_start.nanosec = divmod(round(j * dt * 1e9), 1_000_000_000)
        msg.points.append(out)
    return msg


def msg_to_horizon(msg: object) -> Horizon:
    """Decode and validate a reference message. Raises HorizonError naming the defect."""
    points = list(msg.points)  # type: ignore[attr-defined]
    if not points:
        raise HorizonError("reference horizon is empty")
    n = len(points)
    pos, quat, vel, acc, t_from = np.zeros((n, 3)), np.zeros((n, 4)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)
    for j, p in enumerate(points):
        if len(p.transforms) != 1:
            raise HorizonError(f"reference point {j} has {len(p.transforms)} transforms, expected 1")
        tf = p.transforms[0]
        pos[j] = (tf.translation.x, tf.translation.y, tf.translation.z)
        q = tf.rotation
        quat[j] = (q.x, q.y, q.z, q.w)
        if p.velocities:
            v = p.velocities[0].linear
            vel[j] = (v.x, v.y, v.z)
        if p.accelerations:
            a = p.accelerations[0].linear
            acc[j] = (a.x, a.y, a.z)
        t_from[j] = p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec
    stamp = msg.header.stamp  # type: ignore[attr-defined]
    return validate_horizon(int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec), pos, quat, vel, acc, t_from)


def validate_horizon(
    stamp_ns: int,
    pos: NDArray[np.float64],
    quat: NDArray[np.float64],
    vel: NDArray[np.float64],
    acc: NDArray[np.float64],
    t_from: NDArray[np.float64],
) -> Horizon:
    """The Horizon of decoded points (quaternions (n, 4) as x y z w, times from start (n,)), or the
    HorizonError naming their first defect: a point without orientation, a non-finite value, a value
    beyond a flight's bounds, or uneven spacing in time. Shared by the message and the CDR decoders."""
    n = len(t_from)
    yaw = np.zeros(n)
    for j, (qx, qy, qz, qw) in enumerate(quat.tolist()):
        norm_sq = qx * qx + qy * qy + qz * qz + qw * qw
        if not (math.isfinite(norm_sq) and norm_sq > 1e-12):
            raise HorizonError(f"reference point {j} has no orientation (quaternion norm^2 {norm_sq})")
        # atan2 of the unnormalised products: the 1/|q|^2 factor cancels.
        yaw[j] = math.atan2(2.0 * (qw * qz + qx * qy), norm_sq - 2.0 * (qy * qy + qz * qz))
    if not (
        np.all(np.isfinite(pos)) and np.all(np.isfinite(vel)) and np.all(np.isfinite(acc)) and np.all(np.isfinite(yaw))
    ):
        raise HorizonError("reference horizon contains non-finite values")
    why = flight_bound_violation(
        (
            ("position", pos, MAX_POSITION, "m"),
            ("velocity", vel, MAX_VELOCITY, "m/s"),
            ("acceleration", acc, MAX_ACCELERATION, "m/s^2"),
        )
    )
    if why:
        raise HorizonError(f"reference {why}")
    dt = float(t_from[1] - t_from[0]) if n > 1 else 0.0
    if n > 1 and (dt <= 0 or not np.allclose(np.diff(t_from), dt, atol=1e-6)):
        raise HorizonError("reference points are not evenly spaced in time_from_start")
    return Horizon(stamp_ns, dt, pos, vel, acc, np.unwrap(yaw))
