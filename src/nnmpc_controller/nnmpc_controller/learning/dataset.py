"""Training data for the neural ODE: recorded flights -> aligned arrays -> windows (the paper's Figure 6).

A flight is the tick-aligned state x_k (odometry of tick k) and input u_k
(the command of tick k, held over [t_k, t_k+1]), read through the one bag
reader (:func:`nnmpc_controller.bags.reader.read_flight`). Ticks without a
finite state and command, irregular steps and ticks near the ground (where
contact makes the dynamics non-smooth) or beyond 60° of tilt split a flight into segments; a
window never crosses a split. A window of length l holds l consecutive
states and the l - 1 inputs between them. Train, validation and test sets
are split by flight, never by window, so no test window overlaps training
data. No rclpy here.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
from numpy.typing import NDArray

from quad_common import N_INPUT, N_STATE

__all__ = [
    "DatasetError",
    "FlightData",
    "Split",
    "Windows",
    "bag_paths",
    "cut_windows",
    "fingerprint",
    "flight_from_arrays",
    "load_flights",
    "makima_derivatives",
    "split_by_flight",
]

FloatArray = NDArray[np.float64]
GROUND_MARGIN_M = 0.2
MAX_TILT_RAD = np.radians(60.0)  # beyond it a flight has left the envelope (and Euler angles near their singularity)


class DatasetError(ValueError):
    """Training data that cannot be used; the message names the file or flight and why."""


@dataclass(frozen=True)
class FlightData:
    """One flight's usable segments: each (t (K,), states (K, 12), inputs (K - 1, 4))."""

    name: str
    segments: tuple[tuple[FloatArray, FloatArray, FloatArray], ...]
    dt: float

    @property
    def n_ticks(self) -> int:
        return sum(len(seg[0]) for seg in self.segments)


@dataclass(frozen=True)
class Windows:
    """Windows of ``length`` states: states (n, l, 12), inputs (n, l - 1, 4), flight index (n,)."""

    states: FloatArray
    inputs: FloatArray
    flight: NDArray[np.int64]
    dt: float

    @property
    def length(self) -> int:
        return int(self.states.shape[1])

    def __len__(self) -> int:
        return int(self.states.shape[0])


@dataclass(frozen=True)
class Split:
    train: tuple[FlightData, ...]
    validation: tuple[FlightData, ...]
    test: tuple[FlightData, ...]

    def names(self) -> dict[str, list[str]]:
        return {k: [f.name for f in getattr(self, k)] for k in ("train", "validation", "test")}


def flight_from_arrays(name: str, t: FloatArray, states: FloatArray, commands: FloatArray, dt: float | None = None) -> FlightData:
    """Segment per-tick arrays (command k applied after state k) into usable runs."""
    t = np.asarray(t, dtype=float)
    states = np.asarray(states, dtype=float)
    commands = np.asarray(commands, dtype=float)
    if states.ndim != 2 or states.shape[1] != N_STATE or commands.shape != (len(states), N_INPUT) or t.shape != (len(states),):
        raise DatasetError(f"{name}: need t (K,), states (K, {N_STATE}), commands (K, {N_INPUT}); got {t.shape}, {states.shape}, {commands.shape}")
    if len(t) < 2:
        raise DatasetError(f"{name}: fewer than 2 ticks")
    if dt is None:
        dt = float(np.median(np.diff(t)))
    if not (math.isfinite(dt) and dt > 0):
        raise DatasetError(f"{name}: tick period {dt!r} is not positive")
    good_state = (
        np.all(np.isfinite(states), axis=1)
        & (states[:, 2] > GROUND_MARGIN_M)
        & np.all(np.abs(states[:, 3:5]) <= MAX_TILT_RAD, axis=1)
    )
    good_cmd = np.all(np.isfinite(commands), axis=1)
    steps_ok = np.abs(np.diff(t) - dt) < 1e-6 * max(dt, 1.0)
    # transition k -> k+1 is usable if both states are good, the command of k is, and the step is regular
    usable = good_state[:-1] & good_state[1:] & good_cmd[:-1] & steps_ok
    segments = []
    k = 0
    n = len(usable)
    while k < n:
        if not usable[k]:
            k += 1
            continue
        j = k
        while j < n and usable[j]:
            j += 1
        # transitions k..j-1 -> states k..j, inputs k..j-1
        segments.append((t[k : j + 1].copy(), states[k : j + 1].copy(), commands[k:j].copy()))
        k = j
    if not segments:
        raise DatasetError(f"{name}: no usable transitions (non-finite values, no commands or all near the ground)")
    return FlightData(name, tuple(segments), dt)


def bag_paths(sources: Iterable[Path | str]) -> list[Path]:
    """Bag files from files and folders (``*.mcap`` in a folder, sorted); errors name what is missing."""
    out: list[Path] = []
    for src in sources:
        p = Path(src)
        if p.is_dir():
            found = sorted(p.glob("*.mcap"))
            if not found:
                raise DatasetError(f"{p}: folder holds no .mcap bags")
            out.extend(found)
        elif p.is_file():
            out.append(p)
        else:
            raise DatasetError(f"{p}: no such bag or folder")
    if not out:
        raise DatasetError("no bags given")
    return out


def load_flights(sources: Iterable[Path | str]) -> list[FlightData]:
    """Every bag of ``sources`` as a flight (through the one bag reader)."""
    from nnmpc_controller.bags.reader import read_flight

    flights = []
    seen: dict[object, str] = {}
    for path in bag_paths(sources):
        fl = read_flight(path)
        flight = flight_from_arrays(str(path), fl.t, fl.states, fl.commands)
        # the same flight twice (two paths to one file, or a copy) would leak across the split
        for key in (path.resolve(), fingerprint([flight], names=False)):
            if key in seen:
                raise DatasetError(f"{path}: the same flight as {seen[key]} (given twice, or a copy)")
            seen[key] = str(path)
        flights.append(flight)
    return flights


def split_by_flight(flights: Sequence[FlightData], fractions: tuple[float, float] = (0.15, 0.15), seed: int = 0) -> Split:
    """Shuffle flights (seeded, by name) into train / validation / test; at least one flight each.

    ``fractions`` are the validation and test shares; needs 3 or more flights.
    """
    if len(flights) < 3:
        raise DatasetError(f"{len(flights)} flight(s): a split by flight needs at least 3 (train, validation, test)")
    ordered = sorted(flights, key=lambda f: f.name)
    perm = np.random.default_rng(seed).permutation(len(ordered))
    n_val = max(1, round(fractions[0] * len(ordered)))
    n_test = max(1, round(fractions[1] * len(ordered)))
    if n_val + n_test >= len(ordered):
        n_val, n_test = 1, 1
    picked = [ordered[i] for i in perm]
    return Split(tuple(picked[n_val + n_test :]), tuple(picked[:n_val]), tuple(picked[n_val : n_val + n_test]))


def cut_windows(flights: Sequence[FlightData], length: int, stride: int = 1) -> Windows:
    """Every window of ``length`` consecutive states (start every ``stride`` ticks) inside a segment."""
    if length < 2:
        raise DatasetError(f"window length {length}: must be >= 2")
    if stride < 1:
        raise DatasetError(f"window stride {stride}: must be >= 1")
    dts = {round(f.dt, 9) for f in flights}
    if len(dts) > 1:
        raise DatasetError(f"flights have different tick periods {sorted(dts)}")
    states, inputs, index = [], [], []
    for i, fl in enumerate(flights):
        for _, xs, us in fl.segments:
            for k in range(0, len(xs) - length + 1, stride):
                states.append(xs[k : k + length])
                inputs.append(us[k : k + length - 1])
                index.append(i)
    if not states:
        longest = max((len(s[0]) for f in flights for s in f.segments), default=0)
        raise DatasetError(f"no window of {length} ticks fits (longest usable segment: {longest} ticks)")
    return Windows(np.array(states), np.array(inputs), np.array(index, dtype=np.int64), float(flights[0].dt))


def makima_derivatives(flight: FlightData) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Derivative targets for the warm start, one per transition: (states, inputs, x_dot).

    Input u_k acts over [t_k, t_k+1] only, so the target paired with it is
    the mean rate over that tick, (x_{k+1} - x_k) / dt, at the state in the
    middle of the tick, which the modified Akima interpolant supplies (smooth,
    no Runge overshoot). The interpolant's own derivative at the ticks (the
    paper's reading) mixes u_{k-1} and u_k at the input jumps; on a known
    linear system it gave a warm start with a 12 (of 2) error in A against
    0.3 for this pairing (tests/test_neural_ode.py).
    """
    from scipy.interpolate import Akima1DInterpolator

    xs_all, us_all, ds_all = [], [], []
    for t, xs, us in flight.segments:
        if len(t) < 3:
            continue
        spline = Akima1DInterpolator(t, xs, axis=0, method="makima")
        xs_all.append(spline(0.5 * (t[:-1] + t[1:])))
        us_all.append(us)
        ds_all.append(np.diff(xs, axis=0) / np.diff(t)[:, None])
    if not xs_all:
        raise DatasetError(f"{flight.name}: no segment long enough (3 ticks) for derivative estimates")
    return np.concatenate(xs_all), np.concatenate(us_all), np.concatenate(ds_all)


def fingerprint(flights: Sequence[FlightData], names: bool = True) -> str:
    """sha256 of the flights' file names and arrays, in name order: which data a model was trained on.

    ``names=False`` hashes the arrays only (the same flight under another name).
    """
    h = hashlib.sha256()
    for fl in sorted(flights, key=lambda f: f.name):
        if names:
            h.update(Path(fl.name).name.encode())
        for t, xs, us in fl.segments:
            for arr in (t, xs, us):
                h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
    return h.hexdigest()
