"""The ``rotorpy`` plant: RotorPy's ``Multirotor`` behind the :class:`~quad_sim.simulator.Plant` protocol.

Why: until issue 14 everything the stack proved, it proved against the dynamics this project wrote itself
(:func:`quad_common.dynamics.state_derivative`). RotorPy 3.0.0 (Folk, Paulos and Kumar, arXiv:2306.04485) is
dynamics no one here wrote, with its own aerodynamics (parasitic drag, rotor drag, induced inflow, translational
lift), first-order motor dynamics, ground handling and winds. This module steps it on the same ticks, with the
same command, state, noise and disturbance conventions as the builtin :class:`~quad_sim.simulator.Simulator`,
so either plant can sit behind the node or the in-process harness. RotorPy is a plain dependency, imported when
a plant is built (its import pulls torch, seconds); nothing of it is copied.

Conventions, each one tested in ``tests/quad_sim/test_rotorpy_plant.py``:

- **State.** RotorPy's state is a dict ``x`` (world, m), ``v`` (world, m/s), ``q`` (body-to-world unit
  quaternion, **scalar last** ``[x, y, z, w]``, scipy's order), ``w`` (body rates in body axes, rad/s),
  ``wind`` (world, m/s), ``rotor_speeds`` (rad/s). Ours is ``[x, y, z, phi, theta, psi, vx, vy, vz, p, q, r]``
  with ZYX Euler angles, ``R = Rz(psi) Ry(theta) Rx(phi)`` (:func:`quad_common.dynamics.rotation_matrix`), the
  same world (ENU, z up) and body (FLU, thrust along +z) frames. Positions, velocities and rates map one to
  one; the attitude through :func:`quad_common.conversions.quaternion_from_euler` and
  :func:`~quad_common.conversions.euler_from_quaternion`. RotorPy's quaternion forgets how many turns were
  made, so ``phi`` and ``psi`` are unwrapped to stay within pi of the previous tick's (as the builtin's
  integrated angles do).
- **Rotors.** Our ``rotors[i]`` is RotorPy's ``r{i+1}``; RotorPy's ``rotor_directions = -spin`` (the vehicle
  file's ``to_rotorpy_params``, quad_common/vehicle.py).
- **Input.** The stack's command ``u`` (4,) is in ``params.input_quantity``, clipped to ``[u_min, u_max]``
  as the builtin does: ``thrust`` (per-rotor N) is RotorPy's ``cmd_motor_thrusts``, ``omega_squared`` its
  ``cmd_motor_speeds = sqrt(u)``. RotorPy turns either into rotor speeds, clipped to its speed limits.
- **Held per tick.** ``step(u, duration)`` is one ``Multirotor.step``: the command, the wind velocity and the
  disturbance d are held over the tick. The wind is evaluated once per tick, at the tick's start time and
  position (RotorPy's own ``simulate`` loop also evaluates it once per step, at the step's end time).
- **Switches** (:class:`RotorPyConfig`): ``aero`` is RotorPy's ``aero`` flag; with ``motor_lag`` off the rotor
  speeds are set to the commanded speeds (RotorPy's own conversion and clipping) before each step, so
  ``(cmd - speed) / tau_m`` is exactly 0 and the rotors run at the command from the first instant; a vehicle
  without a motor time constant (the paper's) then gets a placeholder ``tau_m`` of 1 s that never acts, and
  with ``motor_lag`` on it is refused (``motor_time_constant``). ``enable_ground`` is ``SimConfig.ground``.
  RotorPy's ground differs from the builtin's: it acts below z = 1 mm, damps the horizontal velocity by 30 %
  a step and levels the attitude.
- **Disturbance d** (``SimConfig.disturbance_std_*``, the paper's robustness test): applied as on the builtin
  plant, added to RotorPy's linear (world) and angular (body) accelerations, drawn with the same generator
  (:func:`~quad_sim.simulator.draw_disturbance`); RotorPy has no hook for it, so a subclass of ``Multirotor``
  adds it to the derivative its ``_s_dot_fn`` returns. Odometry noise: :func:`~quad_sim.simulator.measured_state`.
- **Randomness.** RotorPy draws from numpy's global generator (``np.random.uniform`` in its Dryden gust
  filter, ``np.random.normal`` for motor noise in every ``Multirotor.step``, even at std 0). The plant runs
  those calls with numpy's global state swapped for its own MT19937 state seeded ``[seed, 2]`` and puts the
  caller's back afterwards: the same seed gives the same flight and the caller's global stream is left as it
  was (not safe against another thread drawing from ``np.random`` during a step).
- **Integrator.** RotorPy integrates each step with ``scipy.integrate.solve_ivp``; the default here is
  DOP853 at rtol 1e-6, atol 1e-8 (RotorPy's own default, RK45 at scipy's rtol 1e-3, was 3 mm off over 5 s of an
  aggressive Hummingbird flight with aerodynamics and motor lag; these settings 2e-8 m).
- **Physics comes from the vehicle file.** RotorPy is built from :meth:`Vehicle.to_rotorpy_params`, so the
  stack's ``params`` must be the vehicle's own (no overrides of m, A_k, ...); RotorPy fixes g = 9.81 m/s^2.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from quad_common.conversions import euler_from_quaternion, quaternion_from_euler
from quad_common.dynamics import N_INPUT, N_STATE
from quad_common.errors import InvalidParameterError, VehicleError
from quad_common.params import QuadParams
from quad_common.vehicle import IN_MEMORY, Vehicle, load_vehicle
from quad_sim.simulator import SimConfig, SimulationError, draw_disturbance, measured_state

__all__ = [
    "INTEGRATOR_METHODS",
    "ROTORPY_GRAVITY",
    "WIND_KINDS",
    "RotorPyConfig",
    "RotorPyPlant",
    "from_rotorpy_state",
    "to_rotorpy_state",
]

FloatArray = NDArray[np.float64]
Vector3 = tuple[float, float, float]

WIND_KINDS: Final[tuple[str, ...]] = ("none", "constant", "sinusoid", "dryden")
INTEGRATOR_METHODS: Final[tuple[str, ...]] = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")
ROTORPY_GRAVITY: Final[float] = 9.81  # Multirotor.g, fixed in RotorPy 3.0.0
MAX_WIND_M_S: Final[float] = 100.0  # a unit-mistake guard on every wind speed
PLACEHOLDER_TAU_M_S: Final[float] = 1.0  # tau_m for a vehicle without motor lag, with motor_lag off (never acts)

# The RotorPyConfig fields each wind kind reads; the others must keep their defaults (an unread setting is refused).
_WIND_FIELDS: Final[dict[str, tuple[str, ...]]] = {
    "none": (),
    "constant": ("wind_velocity",),
    "sinusoid": ("wind_amplitude", "wind_frequency", "wind_phase"),
    "dryden": ("dryden_avg_wind", "dryden_sig_wind", "dryden_altitude"),
}


@dataclass(frozen=True)
class RotorPyConfig:
    """The RotorPy plant's options (the node's read-only ``rotorpy.*`` parameters), validated once.

    Errors name the node parameter (``rotorpy.<field>``). Wind speeds are world-frame m/s; the sinusoid and
    Dryden settings carry RotorPy's names and defaults (``SinusoidWind(amplitudes, frequencies, phase)``,
    ``DrydenGust(avg_wind, sig_wind, altitude)``).
    """

    aero: bool = True  # RotorPy's aerodynamics: parasitic drag, rotor drag, induced inflow, translational lift
    motor_lag: bool = True  # RotorPy's first-order motor dynamics (tau_m of the vehicle file)
    wind: str = "none"  # one of WIND_KINDS
    wind_velocity: Vector3 = (0.0, 0.0, 0.0)  # constant: the wind [m/s]
    wind_amplitude: Vector3 = (1.0, 1.0, 1.0)  # sinusoid: amplitude per axis [m/s]
    wind_frequency: Vector3 = (1.0, 1.0, 1.0)  # sinusoid: frequency per axis [Hz]
    wind_phase: Vector3 = (0.0, 0.0, 0.0)  # sinusoid: phase offset per axis [s]
    dryden_avg_wind: Vector3 = (0.0, 0.0, 0.0)  # dryden: mean wind [m/s]
    dryden_sig_wind: Vector3 = (1.0, 1.0, 1.0)  # dryden: turbulence intensity per axis [m/s]
    dryden_altitude: float = 2.0  # dryden: operating altitude for the turbulence length scales [m]
    integrator: str = "DOP853"  # solve_ivp method (not a node parameter)
    rtol: float = 1e-6  # solve_ivp rtol
    atol: float = 1e-8  # solve_ivp atol

    def __post_init__(self) -> None:
        for name in ("aero", "motor_lag"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidParameterError(f"rotorpy.{name}", getattr(self, name), "must be true or false")
        if self.wind not in WIND_KINDS:
            raise InvalidParameterError("rotorpy.wind", self.wind, f"unknown wind; known: {', '.join(WIND_KINDS)}")
        for name, low in (
            ("wind_velocity", -MAX_WIND_M_S),
            ("wind_amplitude", -MAX_WIND_M_S),
            ("wind_frequency", 0.0),
            ("wind_phase", -1e6),
            ("dryden_avg_wind", -MAX_WIND_M_S),
            ("dryden_sig_wind", 0.0),
        ):
            high = 1e6 if name == "wind_phase" else MAX_WIND_M_S
            _check_vector(f"rotorpy.{name}", getattr(self, name), low, high)
        _check_scalar("rotorpy.dryden_altitude", self.dryden_altitude, 1e-3, 1e4)
        if self.integrator not in INTEGRATOR_METHODS:
            raise InvalidParameterError(
                "rotorpy.integrator",
                self.integrator,
                f"unknown solve_ivp method; known: {', '.join(INTEGRATOR_METHODS)}",
            )
        _check_scalar("rotorpy.rtol", self.rtol, 1e-14, 1e-1)
        _check_scalar("rotorpy.atol", self.atol, 1e-16, 1e-1)
        self._check_unread()

    def _check_unread(self) -> None:
        """Refuse a wind setting the chosen wind does not read, and a wind RotorPy could not apply."""
        for kind, names in _WIND_FIELDS.items():
            for name in names:
                value = getattr(self, name)
                if kind != self.wind and value != _default(name):
                    raise InvalidParameterError(
                        f"rotorpy.{name}",
                        value,
                        f"is read with rotorpy.wind = {kind!r} only; rotorpy.wind is {self.wind!r}",
                    )
        if self.wind != "none" and not self.aero:
            raise InvalidParameterError(
                "rotorpy.wind",
                self.wind,
                "RotorPy's wind acts only through its aerodynamic terms (the airspeed): it needs rotorpy.aero = true",
            )

    def changed_fields(self) -> tuple[str, ...]:
        """The fields that differ from their defaults, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(self) if getattr(self, f.name) != _default(f.name))

    def integrator_kwargs(self) -> dict[str, Any]:
        """``integrator_kwargs`` for RotorPy's ``Multirotor`` (passed to ``solve_ivp``)."""
        return {"method": self.integrator, "rtol": self.rtol, "atol": self.atol}


def _default(name: str) -> Any:
    """The declared default of one :class:`RotorPyConfig` field."""
    return {f.name: f.default for f in dataclasses.fields(RotorPyConfig)}[name]


def _check_scalar(name: str, value: Any, low: float, high: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InvalidParameterError(name, value, "must be a finite number")
    if not low <= value <= high:
        raise InvalidParameterError(name, value, f"must lie in [{low}, {high}]")


def _check_vector(name: str, value: Any, low: float, high: float) -> None:
    if not isinstance(value, tuple) or len(value) != 3:
        raise InvalidParameterError(name, value, "must be 3 numbers [x, y, z]")
    for item in value:
        if isinstance(item, bool) or not isinstance(item, (int, float)) or not math.isfinite(item):
            raise InvalidParameterError(name, value, "must be 3 finite numbers")
        if not low <= item <= high:
            raise InvalidParameterError(name, value, f"each entry must lie in [{low}, {high}]")


# ---------------------------------------------------------------------------------------------------------------
# The state mapping.


def to_rotorpy_state(
    state: ArrayLike, rotor_speeds: ArrayLike, wind: ArrayLike = (0.0, 0.0, 0.0)
) -> dict[str, FloatArray]:
    """Our 12-vector (plus rotor speeds [rad/s] and wind [m/s, world]) -> RotorPy's state dict."""
    s = np.asarray(state, dtype=float).reshape(N_STATE)
    phi, theta, psi = (float(a) for a in s[3:6])
    return {
        "x": s[0:3].copy(),
        "v": s[6:9].copy(),
        "q": np.array(quaternion_from_euler(phi, theta, psi)),  # [x, y, z, w]
        "w": s[9:12].copy(),
        "wind": np.array(wind, dtype=float).reshape(3),
        "rotor_speeds": np.array(rotor_speeds, dtype=float).reshape(N_INPUT),
    }


def from_rotorpy_state(rstate: dict[str, Any], previous: ArrayLike | None = None) -> FloatArray:
    """RotorPy's state dict -> our 12-vector; ``phi`` and ``psi`` kept within pi of ``previous``'s when given."""
    x, y, z, w = (float(c) for c in np.asarray(rstate["q"], dtype=float))
    phi, theta, psi = euler_from_quaternion(x, y, z, w)
    if previous is not None:
        prev = np.asarray(previous, dtype=float)
        phi, psi = _unwrap(phi, float(prev[3])), _unwrap(psi, float(prev[5]))
    out = np.empty(N_STATE)
    out[0:3] = rstate["x"]
    out[3:6] = (phi, theta, psi)
    out[6:9] = rstate["v"]
    out[9:12] = rstate["w"]
    return out


def _unwrap(angle: float, previous: float) -> float:
    """``angle`` plus the whole turns that bring it within pi of ``previous`` (unchanged when already there)."""
    turns = round((previous - angle) / (2.0 * math.pi))
    return angle + 2.0 * math.pi * turns if turns else angle


# ---------------------------------------------------------------------------------------------------------------
# Building RotorPy's objects (imported here, not at module import).


@functools.cache
def _disturbed_multirotor() -> type[Any]:
    """RotorPy's ``Multirotor`` plus the disturbance d on its accelerations (RotorPy has no hook for it)."""
    from rotorpy.vehicles.multirotor import Multirotor

    class DisturbedMultirotor(Multirotor):  # type: ignore[misc]  # RotorPy ships no type information
        """``Multirotor`` whose derivative adds ``disturbance`` (6,): v_dot (world) then w_dot (body); None = off."""

        disturbance: FloatArray | None = None

        def _s_dot_fn(self, t: float, s: FloatArray, cmd_rotor_speeds: FloatArray) -> FloatArray:
            s_dot: FloatArray = super()._s_dot_fn(t, s, cmd_rotor_speeds)
            if self.disturbance is not None:
                s_dot[3:6] += self.disturbance[0:3]
                s_dot[10:13] += self.disturbance[3:6]
            return s_dot

    return DisturbedMultirotor


def _quad_params(vehicle: Vehicle, options: RotorPyConfig) -> dict[str, Any]:
    """RotorPy's ``quad_params`` for ``vehicle``; VehicleError names the field RotorPy cannot take."""
    if vehicle.gravity != ROTORPY_GRAVITY:
        raise VehicleError(
            IN_MEMORY, "gravity", f"RotorPy's Multirotor fixes g = {ROTORPY_GRAVITY} m/s^2, got {vehicle.gravity!r}"
        )
    if options.motor_lag and vehicle.motor_time_constant == 0.0:
        raise VehicleError(
            IN_MEMORY,
            "motor_time_constant",
            "is 0 (no motor lag), but RotorPy's motor model divides by tau_m: give the vehicle a time constant > 0 "
            "or turn the motor lag off (rotorpy.motor_lag = false)",
        )
    if not options.motor_lag and vehicle.motor_time_constant == 0.0:
        # Without motor lag the rotor speeds are set to the command, so tau_m never acts; RotorPy divides by it.
        vehicle = dataclasses.replace(vehicle, motor_time_constant=PLACEHOLDER_TAU_M_S)
    return vehicle.to_rotorpy_params()


def _make_wind(options: RotorPyConfig) -> Any:
    """The RotorPy wind object of ``options.wind``."""
    from rotorpy.wind.default_winds import ConstantWind, NoWind, SinusoidWind
    from rotorpy.wind.dryden_winds import DrydenGust

    if options.wind == "constant":
        return ConstantWind(*options.wind_velocity)
    if options.wind == "sinusoid":
        return SinusoidWind(
            amplitudes=np.array(options.wind_amplitude),
            frequencies=np.array(options.wind_frequency),
            phase=np.array(options.wind_phase),
        )
    if options.wind == "dryden":
        return DrydenGust(
            avg_wind=np.array(options.dryden_avg_wind),
            sig_wind=np.array(options.dryden_sig_wind),
            altitude=options.dryden_altitude,
        )
    return NoWind()


def _check_params(vehicle: Vehicle, params: QuadParams) -> None:
    """The stack's ``params`` must be the vehicle's own: RotorPy's physics comes from the vehicle file alone."""
    own = vehicle.to_quad_params()
    for f in dataclasses.fields(QuadParams):
        if getattr(params, f.name) != getattr(own, f.name):
            raise InvalidParameterError(
                f.name,
                getattr(params, f.name),
                f"the rotorpy plant takes its physics from vehicle {vehicle.name!r} ({f.name} = "
                f"{getattr(own, f.name)!r}); RotorPy's Multirotor is built from the vehicle file, so edit that instead",
            )


@dataclass
class RotorPyPlant:
    """RotorPy's ``Multirotor`` stepped on the stack's ticks; ``state`` is our 12-vector (module docstring)."""

    vehicle: Vehicle
    params: QuadParams
    config: SimConfig = field(default_factory=SimConfig)
    initial_state: dataclasses.InitVar[ArrayLike | None] = None
    rotorpy: RotorPyConfig = field(default_factory=RotorPyConfig)
    rotor_speeds: dataclasses.InitVar[ArrayLike | None] = None  # initial rotor speeds [rad/s]; None = hover
    time: float = 0.0

    def __post_init__(self, initial_state: ArrayLike | None, rotor_speeds: ArrayLike | None) -> None:
        _check_params(self.vehicle, self.params)
        quad_params = _quad_params(self.vehicle, self.rotorpy)
        self._speed_limits = (float(quad_params["rotor_speed_min"]), float(quad_params["rotor_speed_max"]))
        self._k_eta = float(quad_params["k_eta"])
        abstraction = "cmd_motor_thrusts" if self.params.input_quantity == "thrust" else "cmd_motor_speeds"
        self.multirotor: Any = _disturbed_multirotor()(
            quad_params,
            control_abstraction=abstraction,
            aero=self.rotorpy.aero,
            enable_ground=self.config.ground,
            integrator_kwargs=self.rotorpy.integrator_kwargs(),
        )
        self._wind = _make_wind(self.rotorpy)
        self.wind_velocity: FloatArray = np.zeros(3)  # the wind of the last tick [m/s, world]
        self._rng = np.random.default_rng(self.config.seed)  # disturbance d, as the builtin's
        self._noise_rng = np.random.default_rng([self.config.seed, 1])  # odometry noise, as the builtin's
        bits = np.random.MT19937(np.random.SeedSequence([self.config.seed, 2]))
        self._global_rng_state = np.random.RandomState(bits).get_state()  # what RotorPy draws from np.random
        s = np.zeros(N_STATE) if initial_state is None else np.array(initial_state, dtype=float).reshape(N_STATE)
        if not np.all(np.isfinite(s)):
            raise InvalidParameterError("initial_state", s.tolist(), "must be finite")
        self._state = s
        self._rstate = to_rotorpy_state(s, self._initial_speeds(rotor_speeds), self.wind_velocity)

    @classmethod
    def from_vehicle(
        cls,
        vehicle: str,
        params: QuadParams,
        config: SimConfig,
        state: ArrayLike,
        rotorpy: RotorPyConfig | None = None,
    ) -> RotorPyPlant:
        """The plant for ``vehicle`` (a shipped name or a vehicle file path), as ``make_plant`` builds it.

        Raises:
            VehicleError: the vehicle cannot be loaded, or RotorPy cannot take it (the field is named).
            InvalidParameterError: ``params`` is not the vehicle's own, or a bad initial state.
        """
        record = load_vehicle(vehicle)
        try:
            return cls(record, params, config, state, rotorpy or RotorPyConfig())
        except VehicleError as err:  # raised on the record, which does not know its file: name the one given
            raise VehicleError(vehicle if err.path == IN_MEMORY else err.path, err.field, err.reason) from None

    # -- the Plant protocol ----------------------------------------------------------------------------------
    @property
    def state(self) -> FloatArray:
        """Our 12-vector of the true state (ENU world, FLU body, ZYX Euler angles, body rates)."""
        return self._state

    @state.setter
    def state(self, value: ArrayLike) -> None:
        s = np.array(value, dtype=float).reshape(N_STATE)
        if not np.all(np.isfinite(s)):
            raise InvalidParameterError("state", s.tolist(), "must be finite")
        self._state = s
        self._rstate = to_rotorpy_state(s, self._rstate["rotor_speeds"], self._rstate["wind"])

    @property
    def rotor_speed(self) -> FloatArray:
        """RotorPy's rotor speeds now [rad/s], ours ``rotors[i]`` = its ``r{i+1}``."""
        return np.array(self._rstate["rotor_speeds"], dtype=float)

    def step(self, u: ArrayLike, duration: float) -> FloatArray:
        """Advance ``duration`` seconds holding ``u`` (clipped to the limits), the wind and d; returns the state."""
        if not (math.isfinite(duration) and duration > 0):
            raise SimulationError(f"step duration {duration!r} must be finite and > 0 s")
        u_held = np.clip(np.asarray(u, dtype=np.float64), self.params.u_min, self.params.u_max)
        control = self._control(u_held)
        rstate = dict(self._rstate)
        if not self.rotorpy.motor_lag:
            rstate["rotor_speeds"] = self._commanded_speeds(rstate, control)
        self.multirotor.disturbance = draw_disturbance(self.config, self._rng)
        try:
            with self._own_global_rng():
                rstate["wind"] = self._wind_now(rstate["x"], duration)
                new = self.multirotor.step(rstate, control, duration)
        finally:
            self.multirotor.disturbance = None
        s = from_rotorpy_state(new, previous=self._state)
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(new["rotor_speeds"]))):
            raise SimulationError(
                f"the state became non-finite at t = {self.time + duration:.3f} s (u = {u_held.tolist()})"
            )
        self.wind_velocity = np.array(rstate["wind"], dtype=float)
        self._rstate = {key: np.array(value, dtype=float) for key, value in new.items()}
        self._rstate["wind"] = self.wind_velocity.copy()
        self._state = s
        self.time += duration
        return s.copy()

    def prepare(self, duration: float) -> None:
        """Nothing to build: RotorPy's own integrator steps the plant (the :class:`Plant` protocol's hook)."""

    def measure(self) -> FloatArray:
        """The state as odometry reports it: true state plus seeded measurement noise (as the builtin's)."""
        return measured_state(self._state, self.config, self._noise_rng)

    # -- beyond the protocol ---------------------------------------------------------------------------------
    def accelerations(self, u: ArrayLike, wind: ArrayLike | None = None) -> FloatArray:
        """RotorPy's ``[v_dot (world), w_dot (body)]`` (6,) now, the rotors at the speeds ``u`` commands, no d.

        ``wind`` [m/s, world]: the air's velocity to use; None = the last tick's (:attr:`wind_velocity`).
        """
        u_held = np.clip(np.asarray(u, dtype=np.float64), self.params.u_min, self.params.u_max)
        control = self._control(u_held)
        rstate = dict(self._rstate)
        rstate["rotor_speeds"] = self._commanded_speeds(rstate, control)
        rstate["wind"] = self.wind_velocity.copy() if wind is None else np.array(wind, dtype=float).reshape(3)
        out = self.multirotor.statedot(rstate, control, 0.0)
        return np.concatenate([np.asarray(out["vdot"], dtype=float), np.asarray(out["wdot"], dtype=float)])

    def _control(self, u: FloatArray) -> dict[str, FloatArray]:
        """The command in RotorPy's control abstraction: per-rotor thrust [N], or rotor speed sqrt(u) [rad/s]."""
        if self.params.input_quantity == "thrust":
            return {"cmd_motor_thrusts": u.copy()}
        return {"cmd_motor_speeds": np.sqrt(u)}

    def _commanded_speeds(self, rstate: dict[str, FloatArray], control: dict[str, FloatArray]) -> FloatArray:
        """The rotor speeds RotorPy makes of a command (its own conversion, clipped to its limits) [rad/s]."""
        speeds = np.asarray(self.multirotor.get_cmd_motor_speeds(rstate, control), dtype=float)
        low, high = self._speed_limits
        clipped: FloatArray = np.clip(speeds, low, high)
        return clipped

    def _initial_speeds(self, rotor_speeds: ArrayLike | None) -> FloatArray:
        """The given rotor speeds (checked), or the speeds of the hover input (a flight starts in equilibrium)."""
        if rotor_speeds is None:
            rstate = to_rotorpy_state(self._state, np.zeros(N_INPUT))
            return self._commanded_speeds(rstate, self._control(np.array(self.params.hover_u)))
        speeds = np.array(rotor_speeds, dtype=float).reshape(-1)
        low, high = self._speed_limits
        if speeds.shape != (N_INPUT,) or not np.all(np.isfinite(speeds)) or speeds.min() < low or speeds.max() > high:
            raise InvalidParameterError(
                "rotor_speeds", speeds.tolist(), f"must be {N_INPUT} finite rotor speeds in [{low}, {high}] rad/s"
            )
        return speeds

    def _wind_now(self, position: FloatArray, duration: float) -> FloatArray:
        """The wind of this tick [m/s, world], at the tick's start time and position."""
        if hasattr(self._wind, "dt"):
            self._wind.dt = duration  # Dryden: the gust filter advances one tick per update
        return np.array(self._wind.update(self.time, position), dtype=float).reshape(3)

    @contextlib.contextmanager
    def _own_global_rng(self) -> Iterator[None]:
        """Run with numpy's global generator set to this plant's seeded state; the caller's is put back after."""
        saved = np.random.get_state()
        np.random.set_state(self._global_rng_state)
        try:
            yield
        finally:
            self._global_rng_state = np.random.get_state()
            np.random.set_state(saved)
