"""The plant: RK4 at 1 kHz over :func:`quad_common.dynamics.state_derivative` (compiled by CasADi, to the bit).

Rotor commands are held between control ticks (zero-order hold); a ground
plane at z = 0 stops the vehicle sinking; the disturbance d of the paper's
robustness test and odometry measurement noise are seeded and off by default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from quad_common.dynamics import N_INPUT, N_STATE, collective_thrust, rk4_step, rk4_step_floats
from quad_common.errors import InvalidParameterError, NnmpcError
from quad_common.params import DEFAULT_PLANT, PLANTS, QuadParams
from quad_common.symbolic import CompiledRK4, compiled_rk4

if TYPE_CHECKING:
    from quad_sim.rotorpy_plant import RotorPyConfig

__all__ = [
    "DEFAULT_PLANT",
    "NOISE_FIELDS",
    "PLANTS",
    "CommandCheck",
    "Plant",
    "SimConfig",
    "SimulationError",
    "Simulator",
    "check_command",
    "draw_disturbance",
    "make_plant",
    "measured_state",
]

# The plants ``quad_sim`` can step (named in quad_common, which the controller reads too): this project's
# equations, or RotorPy's Multirotor (quad_sim.rotorpy_plant).

# Standard deviations of SimConfig: the disturbance d, then the odometry noise.
NOISE_FIELDS: tuple[str, ...] = (
    "disturbance_std_linear",
    "disturbance_std_angular",
    "noise_std_position",
    "noise_std_attitude",
    "noise_std_velocity",
    "noise_std_rates",
)


class SimulationError(NnmpcError, RuntimeError):
    """The integration blew up or was asked something impossible; never published as odometry."""


@dataclass(frozen=True)
class SimConfig:
    """Integration and noise settings (all validated here, once)."""

    dt_internal: float = 0.001
    disturbance_std_linear: float = 0.0  # m/s^2, world frame, resampled every tick
    disturbance_std_angular: float = 0.0  # rad/s^2, body frame
    noise_std_position: float = 0.0  # m, on published odometry only
    noise_std_attitude: float = 0.0  # rad
    noise_std_velocity: float = 0.0  # m/s
    noise_std_rates: float = 0.0  # rad/s
    seed: int = 0
    ground: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt_internal) and 1e-5 <= self.dt_internal <= 0.1):
            raise InvalidParameterError("dt_internal", self.dt_internal, "must lie in [1e-5, 0.1] s")
        for name in NOISE_FIELDS:
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 100.0):
                raise InvalidParameterError(name, value, "must be a finite standard deviation in [0, 100]")
        if not 0 <= self.seed < 2**63:
            raise InvalidParameterError("seed", self.seed, "must be a non-negative 64-bit integer")


@dataclass(frozen=True)
class CommandCheck:
    """Outcome of validating one rotor command."""

    accepted: bool
    u: NDArray[np.float64] | None  # clipped command when accepted
    clipped: int  # how many entries were outside [u_min, u_max]
    reason: str = ""


def check_command(values: ArrayLike, params: QuadParams) -> CommandCheck:
    """Accept exactly 4 finite numbers; clip them into the input limits."""
    try:
        arr = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        return CommandCheck(False, None, 0, f"not numeric: {exc}")
    if arr.shape != (N_INPUT,):
        return CommandCheck(False, None, 0, f"expected {N_INPUT} values, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        return CommandCheck(False, None, 0, "non-finite value")
    clipped = np.clip(arr, params.u_min, params.u_max)
    return CommandCheck(True, clipped, int(np.count_nonzero(clipped != arr)))


def measured_state(state: NDArray[np.float64], config: SimConfig, rng: np.random.Generator) -> NDArray[np.float64]:
    """``state`` as odometry reports it: plus seeded Gaussian noise of ``config``'s odometry stds (a copy when off).

    Every plant measures through this one function, with its own generator seeded ``[seed, 1]``.
    """
    c = config
    std = np.repeat(
        np.array(
            [c.noise_std_position, c.noise_std_attitude, c.noise_std_velocity, c.noise_std_rates], dtype=np.float64
        ),
        3,
    )
    if not np.any(std):
        return state.copy()
    return state + rng.normal(0.0, 1.0, N_STATE) * std


def _disturbed(config: SimConfig) -> bool:
    """Whether ``config`` draws a disturbance each tick (either of its stds is not zero)."""
    return not (config.disturbance_std_linear == 0.0 and config.disturbance_std_angular == 0.0)


def draw_disturbance(config: SimConfig, rng: np.random.Generator) -> NDArray[np.float64] | None:
    """One tick's disturbance d (6,): linear (world, m/s^2) then angular (body, rad/s^2); None when off.

    Every plant draws it once per ``step`` from its own generator seeded ``seed``, so the same seed gives the
    same sequence on any plant.
    """
    c = config
    if not _disturbed(c):
        return None
    std = np.repeat(np.array([c.disturbance_std_linear, c.disturbance_std_angular], dtype=np.float64), 3)
    return rng.normal(0.0, 1.0, 6) * std


@dataclass
class Simulator:
    """Deterministic quadrotor plant. ``step(u, duration)`` advances the true state."""

    params: QuadParams
    config: SimConfig = field(default_factory=SimConfig)
    state: NDArray[np.float64] = field(default_factory=lambda: np.zeros(N_STATE))
    time: float = 0.0

    def __post_init__(self) -> None:
        self.state = np.array(self.state, dtype=float).reshape(N_STATE)
        if not np.all(np.isfinite(self.state)):
            raise InvalidParameterError("initial_state", self.state.tolist(), "must be finite")
        self._rng = np.random.default_rng(self.config.seed)
        self._noise_rng = np.random.default_rng([self.config.seed, 1])
        # The compiled loop last used, with what it was for: params by identity (they are frozen), so a tick does
        # not key the process's cache by the parameters' values (9-18 us) unless they were replaced.
        self._last_compiled: tuple[QuadParams, float, int, bool, CompiledRK4] | None = None

    def step(self, u: ArrayLike, duration: float) -> NDArray[np.float64]:
        """Advance ``duration`` seconds holding ``u`` (clipped to the limits); returns the state."""
        if not (math.isfinite(duration) and duration > 0):
            raise SimulationError(f"step duration {duration!r} must be finite and > 0 s")
        u_held = np.clip(np.asarray(u, dtype=np.float64), self.params.u_min, self.params.u_max)
        h, n_sub = self._substeps(duration)
        disturbance = self._draw_disturbance()
        s = self._integrate(self.state, u_held, h, n_sub, disturbance)
        if not np.all(np.isfinite(s)):
            raise SimulationError(
                f"the state became non-finite at t = {self.time + duration:.3f} s (u = {u_held.tolist()})"
            )
        self.state = s
        self.time += duration
        return s.copy()

    def prepare(self, duration: float) -> None:
        """Build the compiled loop for steps of ``duration`` s now, so that the first such step does not pay for it
        (30-60 ms on the project's 2-core machine, and CasADi's import the first time in a process)."""
        self._compiled(*self._substeps(duration), _disturbed(self.config))

    def _substeps(self, duration: float) -> tuple[float, int]:
        """The RK4 step h and the number of them in ``duration`` (about ``dt_internal`` each)."""
        n_sub = max(1, round(duration / self.config.dt_internal))
        return duration / n_sub, n_sub

    def _compiled(self, h: float, n_sub: int, with_disturbance: bool) -> CompiledRK4:
        last = self._last_compiled
        if last is not None and last[0] is self.params and last[1:4] == (h, n_sub, with_disturbance):
            return last[4]
        built = compiled_rk4(self.params, h, n_sub, with_disturbance)
        self._last_compiled = (self.params, h, n_sub, with_disturbance, built)
        return built

    def _integrate(
        self, s: NDArray[np.float64], u: NDArray[np.float64], h: float, n_sub: int, d: NDArray[np.float64] | None
    ) -> NDArray[np.float64]:
        """``n_sub`` RK4 steps of ``h``: :func:`rk4_step_floats`'s, bit for bit :func:`rk4_step`'s.

        First compiled (:func:`quad_common.symbolic.compiled_rk4`: the same doubles, five to ten times faster).
        A tick that touches the ground or leaves the finite numbers is flown again from its start on Python
        floats (:meth:`_integrate_floats`), which handle both; so the result is the float loop's either way.
        """
        d_list = None if d is None else np.asarray(d, dtype=np.float64).tolist()
        end, lowest = self._compiled(h, n_sub, d_list is not None).tick(s.tolist(), u.tolist(), d_list)
        if np.isfinite(end).all() and not (self.config.ground and lowest <= 0.0):
            return end
        return self._integrate_floats(s, u, h, n_sub, d)

    def _integrate_floats(
        self, s: NDArray[np.float64], u: NDArray[np.float64], h: float, n_sub: int, d: NDArray[np.float64] | None
    ) -> NDArray[np.float64]:
        """:meth:`_integrate` on Python floats (:func:`rk4_step_floats`), the ground contact after each step."""
        x, u_list = s.tolist(), u.tolist()
        d_list = None if d is None else np.asarray(d, dtype=np.float64).tolist()
        for i in range(n_sub):
            try:
                x = rk4_step_floats(x, u_list, h, self.params, d_list)
            except (ValueError, OverflowError):  # a non-finite state: numpy carries the NaN/inf on to the check
                arr = np.array(x)
                for _ in range(n_sub - i):
                    arr = rk4_step(arr, u, h, self.params, d)
                return arr
            if self.config.ground and x[2] <= 0.0:
                x = self._ground_contact(np.array(x), u).tolist()
        return np.array(x)

    def measure(self) -> NDArray[np.float64]:
        """The state as odometry reports it: true state plus seeded measurement noise."""
        return measured_state(self.state, self.config, self._noise_rng)

    def _draw_disturbance(self) -> NDArray[np.float64] | None:
        return draw_disturbance(self.config, self._rng)

    def _ground_contact(self, s: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
        """Inelastic contact with z = 0; a vehicle resting on the ground does not slide or spin."""
        if s[2] > 0.0:
            return s
        s = s.copy()
        s[2] = 0.0
        s[8] = max(s[8], 0.0)
        lift = collective_thrust(u, self.params) * math.cos(s[3]) * math.cos(s[4])
        if lift <= self.params.m * self.params.g:
            s[6:8] = 0.0
            s[8] = 0.0
            s[9:12] = 0.0
        return s


class Plant(Protocol):
    """What the node steps: the builtin :class:`Simulator` or the RotorPy adapter, interchangeably.

    ``state`` is always this project's 12-vector (ENU world, FLU body, ZYX Euler angles, body rates).
    """

    params: QuadParams
    config: SimConfig
    state: NDArray[np.float64]
    time: float

    def step(self, u: ArrayLike, duration: float) -> NDArray[np.float64]: ...

    def prepare(self, duration: float) -> None:
        """Whatever steps of ``duration`` s need built, built now (the node calls it before tick 0 and when its
        parameters change), so that no step pays for it."""

    def measure(self) -> NDArray[np.float64]: ...


def make_plant(
    plant: str,
    vehicle: str,
    params: QuadParams,
    config: SimConfig,
    state: ArrayLike,
    rotorpy: RotorPyConfig | None = None,
) -> Plant:
    """The plant ``plant`` for ``vehicle`` (a shipped name or a file path) with the stack's ``params``.

    ``rotorpy`` holds the RotorPy plant's options (aerodynamics, motor lag, wind, integrator); the builtin
    plant reads none of them and refuses a non-default one.

    Raises:
        InvalidParameterError: an unknown plant name, or RotorPy options given to the builtin plant.
    """
    if plant == "builtin":
        if rotorpy is not None and rotorpy.changed_fields():
            name = rotorpy.changed_fields()[0]
            raise InvalidParameterError(
                f"rotorpy.{name}", getattr(rotorpy, name), "is read by plant 'rotorpy' only; this plant is 'builtin'"
            )
        return Simulator(params, config, state=np.asarray(state, dtype=float))
    if plant == "rotorpy":
        from quad_sim.rotorpy_plant import RotorPyPlant  # RotorPy is imported only when asked for

        plant_: Plant = RotorPyPlant.from_vehicle(vehicle, params, config, state, rotorpy)
        return plant_
    raise InvalidParameterError("plant", plant, f"unknown plant; known: {', '.join(PLANTS)}")
