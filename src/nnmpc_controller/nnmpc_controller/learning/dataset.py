"""Training data for the neural ODE: recorded flights -> aligned arrays -> windows (the paper's Figure 6).

A flight is the one :class:`~nnmpc_controller.flight.Flight` record: the
tick-aligned state x_k (odometry of tick k) and input u_k (the command of
tick k, held over [t_k, t_k+1]), read through the one bag reader
(:func:`nnmpc_controller.bags.reader.read_flight`) or flown in process by the
harness. Its usable runs (:func:`segments`) are derived here. Ticks without a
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
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from nnmpc_controller.errors import DatasetError
from nnmpc_controller.flight import Flight

__all__ = [
    "DatasetError",
    "Segment",
    "Split",
    "Windows",
    "bag_paths",
    "cut_windows",
    "fingerprint",
    "load_flights",
    "makima_derivatives",
    "segments",
    "split_by_flight",
    "split_keeping",
    "usable_ticks",
]

FloatArray = NDArray[np.float64]
GROUND_MARGIN_M = 0.2
MAX_TILT_RAD = np.radians(60.0)  # beyond it a flight has left the envelope (and Euler angles near their singularity)


class Segment(NamedTuple):
    """One run of usable ticks: t (K,), states (K, 12), and the inputs between them (K - 1, 4)."""

    t: FloatArray
    states: FloatArray
    inputs: FloatArray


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
    train: tuple[Flight, ...]
    validation: tuple[Flight, ...]
    test: tuple[Flight, ...]

    def names(self) -> dict[str, list[str]]:
        return {k: [f.name for f in getattr(self, k)] for k in ("train", "validation", "test")}


def segments(flight: Flight) -> tuple[Segment, ...]:
    """The flight's usable runs of ticks (command k applied after state k); a window never crosses their ends."""
    t, states, commands = flight.t, flight.states, flight.commands
    if len(t) < 2:
        raise DatasetError(f"{flight.name}: fewer than 2 ticks")
    dt = flight.dt
    if not (math.isfinite(dt) and dt > 0):
        raise DatasetError(f"{flight.name}: tick period {dt!r} is not positive")
    good_state = (
        np.all(np.isfinite(states), axis=1)
        & (states[:, 2] > GROUND_MARGIN_M)
        & np.all(np.abs(states[:, 3:5]) <= MAX_TILT_RAD, axis=1)
    )
    good_cmd = np.all(np.isfinite(commands), axis=1)
    steps_ok = np.abs(np.diff(t) - dt) < 1e-6 * max(dt, 1.0)
    # transition k -> k+1 is usable if both states are good, the command of k is, and the step is regular
    usable = good_state[:-1] & good_state[1:] & good_cmd[:-1] & steps_ok
    runs = []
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
        runs.append(Segment(t[k : j + 1].copy(), states[k : j + 1].copy(), commands[k:j].copy()))
        k = j
    if not runs:
        raise DatasetError(
            f"{flight.name}: no usable transitions (non-finite values, no commands or all near the ground)"
        )
    return tuple(runs)


def usable_ticks(flight: Flight) -> int:
    """Ticks inside the flight's usable segments."""
    return sum(len(seg.t) for seg in segments(flight))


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


def load_flights(sources: Iterable[Path | str]) -> list[Flight]:
    """Every bag of ``sources`` as a flight (through the one bag reader), each with usable segments."""
    from nnmpc_controller.bags.reader import read_flight

    flights = []
    seen: dict[object, str] = {}
    for path in bag_paths(sources):
        flight = read_flight(path)
        segments(flight)  # a flight with nothing to train on fails here, by name
        # the same flight twice (two paths to one file, or a copy) would leak across the split
        for key in (path.resolve(), fingerprint([flight], names=False)):
            if key in seen:
                raise DatasetError(f"{path}: the same flight as {seen[key]} (given twice, or a copy)")
            seen[key] = str(path)
        flights.append(flight)
    return flights


def split_by_flight(flights: Sequence[Flight], fractions: tuple[float, float] = (0.15, 0.15), seed: int = 0) -> Split:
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


def split_keeping(
    flights: Sequence[Flight], roles: Mapping[str, str], fractions: tuple[float, float] = (0.15, 0.15), seed: int = 0
) -> Split:
    """The split of a fine-tuning run: a flight that ``roles`` names keeps its role, the new ones are split alone.

    ``roles`` maps a flight's arrays-only :func:`fingerprint` to ``train``, ``validation`` or ``test``: the split
    of the model being fine-tuned. Its training flights so stay out of this run's validation and test sets (a
    validation set that holds them favours the starting weights). The flights it does not name are split by
    :func:`split_by_flight` among themselves, or all trained on when they are fewer than 3.

    Raises:
        DatasetError: a role that is none of the three, or no validation flight in the result.
    """
    bad = sorted({r for r in roles.values() if r not in ("train", "validation", "test")})
    if bad:
        raise DatasetError(f"unknown split role(s) {bad}: expected train, validation or test")
    parts: dict[str, list[Flight]] = {"train": [], "validation": [], "test": []}
    new: list[Flight] = []
    for f in sorted(flights, key=lambda f: f.name):
        role = roles.get(fingerprint([f], names=False))
        (parts[role] if role else new).append(f)
    if len(new) >= 3:
        drawn = split_by_flight(new, fractions, seed)
        for role in parts:
            parts[role].extend(getattr(drawn, role))
    else:
        parts["train"].extend(new)
    if not parts["validation"]:
        raise DatasetError(
            "no validation flight: none of the starting model's validation flights is given, and fewer than 3 new "
            "flights to draw one from"
        )
    return Split(tuple(parts["train"]), tuple(parts["validation"]), tuple(parts["test"]))


def cut_windows(flights: Sequence[Flight], length: int, stride: int = 1) -> Windows:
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
        for _, xs, us in segments(fl):
            for k in range(0, len(xs) - length + 1, stride):
                states.append(xs[k : k + length])
                inputs.append(us[k : k + length - 1])
                index.append(i)
    if not states:
        longest = max((len(s.t) for f in flights for s in segments(f)), default=0)
        raise DatasetError(f"no window of {length} ticks fits (longest usable segment: {longest} ticks)")
    return Windows(np.array(states), np.array(inputs), np.array(index, dtype=np.int64), float(flights[0].dt))


def makima_derivatives(flight: Flight) -> tuple[FloatArray, FloatArray, FloatArray]:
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
    for t, xs, us in segments(flight):
        if len(t) < 3:
            continue
        spline = Akima1DInterpolator(t, xs, axis=0, method="makima")
        xs_all.append(spline(0.5 * (t[:-1] + t[1:])))
        us_all.append(us)
        ds_all.append(np.diff(xs, axis=0) / np.diff(t)[:, None])
    if not xs_all:
        raise DatasetError(f"{flight.name}: no segment long enough (3 ticks) for derivative estimates")
    return np.concatenate(xs_all), np.concatenate(us_all), np.concatenate(ds_all)


def fingerprint(flights: Sequence[Flight], names: bool = True) -> str:
    """sha256 of the flights' file names and arrays, in name order: which data a model was trained on.

    ``names=False`` hashes the arrays only (the same flight under another name).
    """
    h = hashlib.sha256()
    for fl in sorted(flights, key=lambda f: f.name):
        if names:
            h.update(Path(fl.name).name.encode())
        for t, xs, us in segments(fl):
            for arr in (t, xs, us):
                h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
    return h.hexdigest()
