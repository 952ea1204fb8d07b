"""Reference trajectories by name, each with analytic derivatives (DESIGN.md §5).

Every trajectory maps time t (s) to a :class:`TrajectoryPoint` with position,
velocity and acceleration in the world frame (ENU) and yaw with its rate. A
registry picks them by name; ``offset``, ``scale`` (spatial, about the origin
before the offset) and ``time_scale`` (t -> time_scale * t) apply to any of
them, except to those with a built-in speed (``random``, ``circle``,
``lemniscate``), where scaling would silently break the speed they promise.

``circle`` and ``lemniscate`` are the speed-sweep shapes (issue 14, after the
2-12 m/s sweeps of Salzmann et al., "Real-time Neural-MPC", RA-L 2023): a
curve ``q(phi)`` flown with a phase ``phi(t)`` that ramps smoothly from rest
to a constant rate chosen so that the peak speed equals ``speed``. No rclpy
here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from quad_common.errors import NnmpcError

__all__ = [
    "RAMP_ACCEL",
    "SWEEP_DEFAULTS",
    "SWEEP_OPTIONS",
    "TRAJECTORIES",
    "SpeedSweep",
    "Trajectory",
    "TrajectoryError",
    "TrajectoryPoint",
    "make_trajectory",
    "sample_horizon",
]

FloatArray = NDArray[np.float64]
OMEGA = 0.2 * math.pi  # rad/s, the paper's circle and lemniscate rate
# m/s^2: the default ramp of circle/lemniscate raises the peak speed at most this fast
# (for the circle: its tangential acceleration), 0.2 g, so the ramp is never harder than the cruise.
RAMP_ACCEL = 2.0
SMOOTHSTEP_PEAK_SLOPE = 1.5  # max of d/ds (3 s^2 - 2 s^3) on [0, 1], at s = 1/2


class TrajectoryError(NnmpcError, ValueError):
    """Unknown trajectory name or invalid option; the message names it, ``field`` carries it (None: unknown)."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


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


Curve = Callable[[float], tuple[FloatArray, FloatArray, FloatArray]]  # phi -> (q, dq/dphi, d2q/dphi2)


def _ramped_phase(t: float, rate: float, ramp_s: float) -> tuple[float, float, float]:
    """Phase, rate and its derivative: at rest for t <= 0, a smoothstep rate ramp to ``rate`` over ``ramp_s``, then constant.

    phi_dot = rate * (3 s^2 - 2 s^3) with s = t / ramp_s, so phi_ddot = rate * 6 s (1 - s) / ramp_s is
    zero at both ends: the acceleration is continuous (zero at t = 0, the hover the flight starts from).
    Integrated: phi = rate * ramp_s * (s^3 - s^4 / 2), which reaches rate * ramp_s / 2 at the end of the ramp.
    """
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t >= ramp_s:
        return rate * (t - 0.5 * ramp_s), rate, 0.0
    s = t / ramp_s
    return rate * ramp_s * (s**3 - 0.5 * s**4), rate * (3 * s**2 - 2 * s**3), rate * 6 * s * (1 - s) / ramp_s


def _flown(curve: Curve, rate: float, ramp_s: float) -> Shape:
    """The shape p(t) = q(phi(t)) with exact derivatives: v = q' phi_dot, a = q'' phi_dot^2 + q' phi_ddot."""

    def shape(t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        phi, phi_dot, phi_ddot = _ramped_phase(t, rate, ramp_s)
        q, dq, ddq = curve(phi)
        return q, dq * phi_dot, ddq * phi_dot**2 + dq * phi_ddot

    return shape


def _circle_curve(radius: float, height: float) -> Curve:
    """x = r sin(phi), y = r cos(phi), z = height: R_d1's orientation and start (0, r, height); |dq/dphi| = r."""

    def curve(phi: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        s, c = math.sin(phi), math.cos(phi)
        return (
            np.array([radius * s, radius * c, height]),
            np.array([radius * c, -radius * s, 0.0]),
            np.array([-radius * s, -radius * c, 0.0]),
        )

    return curve


def _gerono_curve(size: float, height: float) -> Curve:
    """Lemniscate of Gerono x = a sin(phi), y = a sin(phi) cos(phi) = (a/2) sin(2 phi), z = height.

    |dq/dphi|^2 = a^2 (cos^2 phi + cos^2 2phi) <= 2 a^2, with equality only at phi = k pi (the crossing
    at the centre): the curve's peak speed is a sqrt(2) phi_dot.
    """

    def curve(phi: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        s, c, s2, c2 = math.sin(phi), math.cos(phi), math.sin(2 * phi), math.cos(2 * phi)
        return (
            np.array([size * s, 0.5 * size * s2, height]),
            np.array([size * c, size * c2, 0.0]),
            np.array([-size * s, -2 * size * s2, 0.0]),
        )

    return curve


@dataclass(frozen=True)
class SpeedSweep:
    """A horizontal circle or lemniscate at ``height`` whose peak speed is ``speed``, started from rest.

    The speed-sweep references of Salzmann et al., "Real-time Neural-MPC", RA-L 2023 (circle and
    lemniscate flown at 2-12 m/s), beside R_d1-R_d3. Peak speed means max |v| over the figure once
    the ramp is over: the circle flies at exactly ``speed`` everywhere (phase rate speed / radius);
    the lemniscate reaches ``speed`` at its centre crossing and is slower elsewhere (phase rate
    speed / (size sqrt 2)). During the ramp |v| <= speed too. ``ramp_s`` None: 1.5 speed / RAMP_ACCEL,
    so the peak speed rises at most RAMP_ACCEL m/s^2 (the circle's tangential acceleration). Yaw 0.
    """

    kind: str  # "circle" or "lemniscate"
    size: float  # circle: radius [m]; lemniscate: half-width a [m]
    height: float  # [m] above the ground plane (before the offset)
    speed: float  # peak speed [m/s]
    ramp_s: float | None = None  # [s]

    @property
    def ramp(self) -> float:
        """The ramp's duration [s]."""
        return SMOOTHSTEP_PEAK_SLOPE * self.speed / RAMP_ACCEL if self.ramp_s is None else self.ramp_s

    @property
    def rate(self) -> float:
        """The constant phase rate after the ramp [rad/s]: peak |dq/dphi| times it is ``speed``."""
        return self.speed / (self.size if self.kind == "circle" else self.size * math.sqrt(2.0))

    def build(self) -> Shape:
        size_label = "radius" if self.kind == "circle" else "size"
        for label, value in (
            (size_label, self.size),
            ("height", self.height),
            ("speed", self.speed),
            ("ramp_s", self.ramp),
        ):
            if not (math.isfinite(value) and value > 0):
                raise TrajectoryError(f"trajectory option '{label}' = {value!r} must be finite and > 0", label)
        curve = _circle_curve if self.kind == "circle" else _gerono_curve
        return _flown(curve(self.size, self.height), self.rate, self.ramp)


# name -> (shape factory from options, default offset). R_d3 dips to z = -6: lifted 7 m by default.
TRAJECTORIES: dict[str, tuple[str, tuple[float, float, float]]] = {
    "rd1": ("horizontal circle, radius 3 m at z = 3 m, 10 s period (R_d1)", (0.0, 0.0, 0.0)),
    "rd2": ("spatial circle, radius 3 m, z in [1, 3] m, 10 s period (R_d2)", (0.0, 0.0, 0.0)),
    "rd3": ("lemniscate 12 m x 6 m x 12 m, 10 s period, lifted 7 m (R_d3)", (0.0, 0.0, 7.0)),
    "hover": ("hold (0, 0, 3) m", (0.0, 0.0, 0.0)),
    "step": ("hold (0, 0, 3) m, then step by step_size at step_time", (0.0, 0.0, 0.0)),
    "random": ("seeded smooth excitation, |v| <= v_max, |a| <= a_max (data collection)", (0.0, 0.0, 0.0)),
    "circle": (
        "speed sweep: horizontal circle of radius at height, flown at speed after a smooth ramp from rest",
        (0.0, 0.0, 0.0),
    ),
    "lemniscate": (
        "speed sweep: horizontal figure-eight of half-width size at height, peak speed speed, ramped from rest",
        (0.0, 0.0, 0.0),
    ),
}

# The speed sweeps' own options and their defaults (ramp_s None: from RAMP_ACCEL, see SpeedSweep).
SWEEP_OPTIONS: dict[str, tuple[str, ...]] = {
    "circle": ("radius", "height", "speed", "ramp_s"),
    "lemniscate": ("size", "height", "speed", "ramp_s"),
}
SWEEP_DEFAULTS: dict[str, float] = {"radius": 5.0, "size": 5.0, "height": 3.0, "speed": 4.0}


def _speed_sweep(name: str, options: dict[str, float | None]) -> SpeedSweep | None:
    """The sweep ``name`` asks for, or None for another trajectory; refuses an option given to one that does not take it."""
    takes = SWEEP_OPTIONS.get(name, ())
    for label, value in options.items():
        if value is not None and label not in takes:
            known = f"; it takes {', '.join(takes)}" if takes else ""
            raise TrajectoryError(f"trajectory {name!r} does not take option '{label}'{known}", label)
    if not takes:
        return None
    given = {
        label: SWEEP_DEFAULTS[label] if (v := options[label]) is None else float(v)
        for label in takes
        if label != "ramp_s"
    }
    ramp_s = options["ramp_s"]
    return SpeedSweep(name, given[takes[0]], given["height"], given["speed"], None if ramp_s is None else float(ramp_s))


def _checked_options(
    name: str,
    scale: float,
    time_scale: float,
    finite: dict[str, float],
    step_size: tuple[float, float, float],
    offset: tuple[float, float, float] | None,
) -> tuple[float, float, float]:
    """Refuse a bad common option by name; returns the offset to use (the trajectory's default for None)."""
    for label, value in (("scale", scale), ("time_scale", time_scale)):
        if not (math.isfinite(value) and value > 0):
            raise TrajectoryError(f"trajectory option '{label}' = {value!r} must be finite and > 0", label)
    for label, value in finite.items():
        if not math.isfinite(value):
            raise TrajectoryError(f"trajectory option '{label}' = {value!r} must be finite", label)
    if len(step_size) != 3 or not all(math.isfinite(v) for v in step_size):
        raise TrajectoryError(f"trajectory option 'step_size' = {step_size!r} must be 3 finite numbers", "step_size")
    if name in ("random", *SWEEP_OPTIONS) and (scale != 1.0 or time_scale != 1.0):
        # Their speed (and acceleration) bounds are built in; scaling would break them silently.
        takes = "v_max and a_max" if name == "random" else ", ".join(SWEEP_OPTIONS[name])
        raise TrajectoryError(
            f"trajectory {name!r} takes {takes}, not scale or time_scale", "scale" if scale != 1.0 else "time_scale"
        )
    offset_t = TRAJECTORIES[name][1] if offset is None else tuple(float(v) for v in offset)
    if len(offset_t) != 3 or not all(math.isfinite(v) for v in offset_t):
        raise TrajectoryError(f"trajectory option 'offset' = {offset!r} must be 3 finite numbers", "offset")
    return offset_t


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
    radius: float | None = None,
    size: float | None = None,
    height: float | None = None,
    speed: float | None = None,
    ramp_s: float | None = None,
) -> Trajectory:
    """Build a trajectory from the registry. ``offset=None`` takes the trajectory's default offset.

    ``radius``/``size``, ``height``, ``speed`` and ``ramp_s`` belong to ``circle``/``lemniscate`` only
    (None: their defaults, see SWEEP_DEFAULTS and :class:`SpeedSweep`); another trajectory refuses them.
    """
    if name not in TRAJECTORIES:
        raise TrajectoryError(f"unknown trajectory {name!r}; known: {', '.join(TRAJECTORIES)}", "trajectory")
    finite = {
        "v_max": v_max,
        "a_max": a_max,
        "yaw_amplitude": yaw_amplitude,
        "f_max": f_max,
        "xy_span": xy_span,
        "z_center": z_center,
        "z_amplitude": z_amplitude,
        "step_time": step_time,
    }
    offset_t = _checked_options(name, scale, time_scale, finite, step_size, offset)
    sweep = _speed_sweep(name, {"radius": radius, "size": size, "height": height, "speed": speed, "ramp_s": ramp_s})
    yaw: Callable[[float], tuple[float, float]] = lambda t: (0.0, 0.0)  # noqa: E731
    shapes: dict[str, Callable[[], Shape]] = {
        "rd1": lambda: _circle,
        "rd2": lambda: _spatial_circle,
        "rd3": lambda: _lemniscate,
        "hover": lambda: _hover,
        "step": lambda: _step(step_time, step_size),
    }
    if name == "random":
        shape, yaw = Excitation(
            seed=seed,
            v_max=v_max,
            a_max=a_max,
            yaw_amplitude=yaw_amplitude,
            f_max=f_max,
            xy_span=xy_span,
            z_center=z_center,
            z_amplitude=z_amplitude,
        ).build()
    elif sweep is not None:
        shape = sweep.build()
        if sweep.height + offset_t[2] <= 0:
            raise TrajectoryError(
                f"trajectory option 'offset' = {offset!r} puts the {name} at z = "
                f"{sweep.height + offset_t[2]!r} m, on or below the ground",
                "offset",
            )
    else:
        shape = shapes[name]()
    return Trajectory(name, shape, offset_t, scale, time_scale, yaw)


def sample_horizon(trajectory: Trajectory, t0: float, n_points: int, dt: float) -> list[TrajectoryPoint]:
    """``n_points`` samples at t0, t0 + dt, ... (the N+1-point horizon when n_points = N + 1)."""
    return [trajectory(t0 + j * dt) for j in range(n_points)]
