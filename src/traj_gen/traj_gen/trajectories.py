"""Reference trajectories by name, each with analytic derivatives (DESIGN.md §5).

Every trajectory maps time t (s) to a :class:`TrajectoryPoint` with position,
velocity and acceleration in the world frame (ENU) and yaw with its rate. A
registry picks them by name; ``offset``, ``scale`` (spatial, about the origin
before the offset) and ``time_scale`` (t -> time_scale * t) apply to any of
them. No rclpy here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numpy as np
from numpy.typing import NDArray

from quad_common.errors import NnmpcError

__all__ = [
    "TrajectoryPoint",
    "Trajectory",
    "TrajectoryError",
    "TRAJECTORIES",
    "make_trajectory",
    "sample_horizon",
]

FloatArray = NDArray[np.float64]
OMEGA = 0.2 * math.pi  # rad/s, the paper's circle and lemniscate rate


class TrajectoryError(NnmpcError, ValueError):
    """Unknown trajectory name or invalid option; the message names it."""


class TrajectoryPoint(NamedTuple):
    """One reference sample. Units: m, m/s, m/s^2, rad, rad/s."""

    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    yaw: float
    yaw_rate: float


Shape = Callable[[float], tuple[FloatArray, FloatArray, FloatArray]]


@dataclass(frozen=True)
class Trajectory:
    """A named shape with the common transforms applied."""

    name: str
    shape: Shape
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scale: float = 1.0
    time_scale: float = 1.0
    yaw: Callable[[float], tuple[float, float]] = field(default=lambda t: (0.0, 0.0))

    def __call__(self, t: float) -> TrajectoryPoint:
        ts = self.time_scale
        p, v, a = self.shape(ts * t)
        yaw, yaw_rate = self.yaw(ts * t)
        return TrajectoryPoint(
            self.scale * p + np.asarray(self.offset, dtype=float),
            self.scale * ts * v,
            self.scale * ts * ts * a,
            yaw,
            ts * yaw_rate,
        )

    def start_state(self, drop: float = 1.0) -> FloatArray:
        """The flight's initial 12-state: the reference's first point ``drop`` m lower, at rest (paper, Case 1)."""
        point = self(0.0)
        s = np.zeros(12)
        s[0:3] = point.position - np.array([0.0, 0.0, drop])
        s[2] = max(s[2], 0.0)
        s[5] = point.yaw
        return s


def _circle(t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """R_d1: x = 3 sin(wt), y = 3 cos(wt), z = 3 (cos for y: DESIGN.md §5)."""
    s, c, w = math.sin(OMEGA * t), math.cos(OMEGA * t), OMEGA
    return (
        np.array([3 * s, 3 * c, 3.0]),
        np.array([3 * w * c, -3 * w * s, 0.0]),
        np.array([-3 * w * w * s, -3 * w * w * c, 0.0]),
    )


def _spatial_circle(t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """R_d2: x = 3 sin(wt), y = 2 + 3 cos(wt), z = 2 + cos(wt)."""
    s, c, w = math.sin(OMEGA * t), math.cos(OMEGA * t), OMEGA
    return (
        np.array([3 * s, 2 + 3 * c, 2 + c]),
        np.array([3 * w * c, -3 * w * s, -w * s]),
        np.array([-3 * w * w * s, -3 * w * w * c, -w * w * c]),
    )


def _lemniscate(t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """R_d3: x = -6 sin(wt), y = -6 sin(wt) cos(wt) = -3 sin(2wt), z = 6 cos(wt)."""
    w = OMEGA
    s, c = math.sin(w * t), math.cos(w * t)
    s2, c2 = math.sin(2 * w * t), math.cos(2 * w * t)
    return (
        np.array([-6 * s, -3 * s2, 6 * c]),
        np.array([-6 * w * c, -6 * w * c2, -6 * w * s]),
        np.array([6 * w * w * s, 12 * w * w * s2, -6 * w * w * c]),
    )


def _hover(t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    return np.array([0.0, 0.0, 3.0]), np.zeros(3), np.zeros(3)


def _step(step_time: float, size: tuple[float, float, float]) -> Shape:
    """Hold (0, 0, 3), then jump by ``size`` at ``step_time``: a step-response test (derivatives zero)."""

    def shape(t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        p = np.array([0.0, 0.0, 3.0]) + (np.asarray(size, dtype=float) if t >= step_time else 0.0)
        return p, np.zeros(3), np.zeros(3)

    return shape


@dataclass(frozen=True)
class Excitation:
    """Seeded sum of sines per axis, scaled so |v| <= v_max and |a| <= a_max everywhere.

    The bounds hold analytically: per axis, |v_i| <= sum A_j w_j and
    |a_i| <= sum A_j w_j^2, so the norm over axes is bounded by the root of the
    sum of squares of those per-axis bounds, which the scaling enforces.
    """

    seed: int
    v_max: float = 4.0
    a_max: float = 4.0
    z_center: float = 6.0
    z_amplitude: float = 4.0
    yaw_amplitude: float = 1.0
    xy_span: float = 8.0
    n_harmonics: int = 4
    f_min: float = 0.03
    f_max: float = 0.3

    def build(self) -> tuple[Shape, Callable[[float], tuple[float, float]]]:
        if not (math.isfinite(self.v_max) and math.isfinite(self.a_max) and self.v_max > 0 and self.a_max > 0):
            raise TrajectoryError(f"excitation needs v_max > 0 and a_max > 0, got {self.v_max}, {self.a_max}")
        if not (math.isfinite(self.xy_span) and self.xy_span > 0):
            raise TrajectoryError(f"excitation needs xy_span > 0, got {self.xy_span}")
        if not (math.isfinite(self.z_amplitude) and self.z_amplitude > 0 and self.z_center - self.z_amplitude >= 0.5):
            raise TrajectoryError(
                f"excitation needs z_amplitude > 0 and z_center - z_amplitude >= 0.5 m (above the ground), "
                f"got z_center {self.z_center}, z_amplitude {self.z_amplitude}"
            )
        if not (math.isfinite(self.f_max) and 0 < self.f_min < self.f_max):
            raise TrajectoryError(f"excitation needs 0 < f_min < f_max, got {self.f_min}, {self.f_max}")
        if not (math.isfinite(self.yaw_amplitude) and 0 <= self.yaw_amplitude <= math.pi):
            raise TrajectoryError(f"excitation needs 0 <= yaw_amplitude <= pi, got {self.yaw_amplitude}")
        rng = np.random.default_rng(self.seed)
        freqs = 2 * math.pi * rng.uniform(self.f_min, self.f_max, (4, self.n_harmonics))
        phases = rng.uniform(0, 2 * math.pi, (4, self.n_harmonics))
        amps = rng.uniform(0.2, 1.0, (4, self.n_harmonics)) / self.n_harmonics
        amps[:3] *= np.array([[self.xy_span], [self.xy_span], [self.z_amplitude]])  # raw spans before the bound scaling
        amps[3] *= self.yaw_amplitude  # |psi| <= yaw_amplitude
        vel_bound = np.sqrt(np.sum(np.sum(amps[:3] * freqs[:3], axis=1) ** 2))
        acc_bound = np.sqrt(np.sum(np.sum(amps[:3] * freqs[:3] ** 2, axis=1) ** 2))
        gain = min(1.0, self.v_max / vel_bound, self.a_max / acc_bound)
        amps[:3] *= gain
        # z stays within z_center +- z_amplitude: sum of |amps| for z is at most z_amplitude.
        base = np.array([0.0, 0.0, self.z_center])

        def shape(t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
            arg = freqs[:3] * t + phases[:3]
            a3 = amps[:3]
            p = base + np.sum(a3 * np.sin(arg), axis=1)
            v = np.sum(a3 * freqs[:3] * np.cos(arg), axis=1)
            a = -np.sum(a3 * freqs[:3] ** 2 * np.sin(arg), axis=1)
            return p, v, a

        def yaw(t: float) -> tuple[float, float]:
            arg = freqs[3] * t + phases[3]
            return float(np.sum(amps[3] * np.sin(arg))), float(np.sum(amps[3] * freqs[3] * np.cos(arg)))

        return shape, yaw


# name -> (shape factory from options, default offset). R_d3 dips to z = -6: lifted 7 m by default.
TRAJECTORIES: dict[str, tuple[str, tuple[float, float, float]]] = {
    "rd1": ("horizontal circle, radius 3 m at z = 3 m, 10 s period (R_d1)", (0.0, 0.0, 0.0)),
    "rd2": ("spatial circle, radius 3 m, z in [1, 3] m, 10 s period (R_d2)", (0.0, 0.0, 0.0)),
    "rd3": ("lemniscate 12 m x 6 m x 12 m, 10 s period, lifted 7 m (R_d3)", (0.0, 0.0, 7.0)),
    "hover": ("hold (0, 0, 3) m", (0.0, 0.0, 0.0)),
    "step": ("hold (0, 0, 3) m, then step by step_size at step_time", (0.0, 0.0, 0.0)),
    "random": ("seeded smooth excitation, |v| <= v_max, |a| <= a_max (data collection)", (0.0, 0.0, 0.0)),
}


def make_trajectory(
    name: str,
    *,
    offset: tuple[float, float, float] | None = None,
    scale: float = 1.0,
    time_scale: float = 1.0,
    seed: int = 0,
    v_max: float = 4.0,
    a_max: float = 4.0,
    yaw_amplitude: float = 1.0,
    f_max: float = 0.3,
    xy_span: float = 8.0,
    z_center: float = 6.0,
    z_amplitude: float = 4.0,
    step_time: float = 1.0,
    step_size: tuple[float, float, float] = (1.0, 0.0, 0.0),
) -> Trajectory:
    """Build a trajectory from the registry. ``offset=None`` takes the trajectory's default offset."""
    if name not in TRAJECTORIES:
        raise TrajectoryError(f"unknown trajectory {name!r}; known: {', '.join(TRAJECTORIES)}")
    for label, value in (("scale", scale), ("time_scale", time_scale)):
        if not (math.isfinite(value) and value > 0):
            raise TrajectoryError(f"trajectory option '{label}' = {value!r} must be finite and > 0")
    for label, value in (("v_max", v_max), ("a_max", a_max), ("yaw_amplitude", yaw_amplitude), ("f_max", f_max), ("xy_span", xy_span), ("z_center", z_center), ("z_amplitude", z_amplitude), ("step_time", step_time)):
        if not math.isfinite(value):
            raise TrajectoryError(f"trajectory option '{label}' = {value!r} must be finite")
    if len(step_size) != 3 or not all(math.isfinite(v) for v in step_size):
        raise TrajectoryError(f"trajectory option 'step_size' = {step_size!r} must be 3 finite numbers")
    if name == "random" and (scale != 1.0 or time_scale != 1.0):
        # Its speed and acceleration bounds are built in; scaling would break them silently.
        raise TrajectoryError("trajectory 'random' takes v_max and a_max, not scale or time_scale")
    offset_t = TRAJECTORIES[name][1] if offset is None else tuple(float(v) for v in offset)
    if len(offset_t) != 3 or not all(math.isfinite(v) for v in offset_t):
        raise TrajectoryError(f"trajectory option 'offset' = {offset!r} must be 3 finite numbers")
    yaw: Callable[[float], tuple[float, float]] = lambda t: (0.0, 0.0)  # noqa: E731
    shapes: dict[str, Callable[[], Shape]] = {
        "rd1": lambda: _circle,
        "rd2": lambda: _spatial_circle,
        "rd3": lambda: _lemniscate,
        "hover": lambda: _hover,
        "step": lambda: _step(step_time, step_size),
    }
    if name == "random":
        shape, yaw = Excitation(seed=seed, v_max=v_max, a_max=a_max, yaw_amplitude=yaw_amplitude, f_max=f_max, xy_span=xy_span,
                                z_center=z_center, z_amplitude=z_amplitude).build()
    else:
        shape = shapes[name]()
    return Trajectory(name, shape, offset_t, scale, time_scale, yaw)  # type: ignore[arg-type]


def sample_horizon(trajectory: Trajectory, t0: float, n_points: int, dt: float) -> list[TrajectoryPoint]:
    """``n_points`` samples at t0, t0 + dt, ... (the N+1-point horizon when n_points = N + 1)."""
    return [trajectory(t0 + j * dt) for j in range(n_points)]
