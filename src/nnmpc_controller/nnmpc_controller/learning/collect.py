"""``nnmpc collect``: excitation flights through the ROS 2 graph, recorded to bags, for training.

Each flight is an ordinary ``nnmpc fly --compose`` (lockstep, aerodynamics on; a process
per node with ``compose=False``) of the baseline geometric controller on a
seeded random smooth trajectory, with seeded Gaussian dither added to the rotor inputs so the data excite the
input directions the MPC's B matrix needs, not only the controller's own
feedback. Speed and acceleration bounds and the dither are drawn per flight
from the seed. The vehicle starts on the reference (position and velocity),
which avoids the 1 m take-off transient that saturates the baseline at these
speeds. Flights that leave the envelope (tilt beyond 60°) are kept: the
dataset uses their ticks before that (see :mod:`nnmpc_controller.learning.dataset`).
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from nnmpc_controller.execution import SERIAL, Execution, Job, RunStats, check_graph_domains, run_jobs
from nnmpc_controller.flight import Flight
from quad_common import QuadParams
from quad_common.errors import ConfigError, VehicleError
from quad_common.params import TICK_S
from quad_common.vehicle import DEFAULT_VEHICLE, vehicle_params
from quad_sim.simulator import DEFAULT_PLANT
from traj_gen import Trajectory, make_trajectory

if TYPE_CHECKING:
    from nnmpc_controller.tools.launcher import FlightSpec

__all__ = ["DITHER_SHARE", "CollectSpec", "collect", "collect_flight", "excitation_trajectory", "flight_settings"]

DITHER_SHARE = 0.4 / 9.0  # the default dither std as a share of the input span: the paper vehicle's 0.4 of 0..9


@dataclass(frozen=True)
class CollectSpec:
    """The dataset: ``flights`` flights of ``duration`` s from seeds ``seed``, ``seed + 1``, ..."""

    out: Path
    flights: int = 24
    seed: int = 0
    duration: float = 60.0
    dither_std: float | None = None  # in the vehicle's input units; None: DITHER_SHARE of its input span (paper: 0.4)
    v_max: tuple[float, float] = (6.0, 10.0)  # the sum-of-sines bound: the peaks reached are about half of it
    a_max: tuple[float, float] = (3.0, 6.0)
    yaw_amplitude: float = 0.4
    f_max: float = 0.15
    xy_span: float = 20.0
    z_center: float = 6.0
    z_amplitude: float = 4.0
    aerodynamics: bool = True
    controller: str = "geometric"  # who flies: the baseline needs no model; "nnmpc" collects where the model is used
    model: str | None = None  # the model folder the controller flies with (nnmpc, nmpc-node); None: the shipped default
    vehicle: str = DEFAULT_VEHICLE
    plant: str = DEFAULT_PLANT
    rate_hz: float = 1.0 / TICK_S
    # the four nodes of each flight in one process (nnmpc fly --compose): the same bags (tested), about 1.5x
    # less CPU, and flights side by side on N workers do not slow each other down; False: a process per node
    compose: bool = True

    @property
    def params(self) -> QuadParams:
        """The vehicle's stack parameters (its input limits bound the dither and judge saturation)."""
        return vehicle_params(self.vehicle)

    @property
    def dither(self) -> float:
        """The dither std in the vehicle's input units: as given, or DITHER_SHARE of its input span."""
        p = self.params
        return self.dither_std if self.dither_std is not None else DITHER_SHARE * (p.u_max - p.u_min)

    def validate(self) -> None:
        if self.flights < 1:
            raise ConfigError(f"--flights {self.flights}: need at least 1")
        if not (math.isfinite(self.duration) and self.duration >= 1.0):
            raise ConfigError(f"--duration {self.duration}: need at least 1 s")
        try:
            span = self.params.u_max - self.params.u_min
        except VehicleError as exc:
            raise ConfigError(f"--vehicle: {exc}", field="vehicle") from exc
        if not (math.isfinite(self.dither) and 0.0 <= self.dither <= span / 3.0):
            raise ConfigError(
                f"--dither {self.dither}: need 0 <= dither <= {span / 3.0:g} (a third of {self.vehicle}'s input span)",
                field="dither_std",
            )
        for name, (lo, hi) in (("v-max", self.v_max), ("a-max", self.a_max)):
            if not (0 < lo <= hi and math.isfinite(hi)):
                raise ConfigError(f"--{name} {lo} {hi}: need 0 < low <= high")
        if self.seed < 0:
            raise ConfigError(f"--seed {self.seed}: must be >= 0")
        from nnmpc_controller.controllers import CONTROLLER_SETTINGS, CONTROLLERS

        if self.controller not in CONTROLLERS:
            raise ConfigError(f"--controller {self.controller!r}: unknown; known: {', '.join(CONTROLLERS)}")
        if self.model and "model_path" not in CONTROLLER_SETTINGS[self.controller]:
            raise ConfigError(f"--model {self.model}: controller {self.controller!r} flies no learned model")


def excitation_trajectory(spec: CollectSpec, seed: int, v_max: float, a_max: float) -> Trajectory:
    """The random trajectory that flight ``seed`` of ``spec`` flies (what traj_gen builds from the same options)."""
    return make_trajectory(
        "random",
        seed=seed,
        v_max=v_max,
        a_max=a_max,
        yaw_amplitude=spec.yaw_amplitude,
        f_max=spec.f_max,
        xy_span=spec.xy_span,
        z_center=spec.z_center,
        z_amplitude=spec.z_amplitude,
    )


def flight_settings(spec: CollectSpec, seed: int) -> dict[str, Any]:
    """The per-flight draw: trajectory bounds and the start state on the reference."""
    rng = np.random.default_rng([seed, 7])
    v_max = float(rng.uniform(*spec.v_max))
    a_max = float(rng.uniform(*spec.a_max))
    start = excitation_trajectory(spec, seed, v_max, a_max)(0.0)
    initial = np.zeros(12)
    initial[0:3], initial[5], initial[6:9] = start.position, start.yaw, start.velocity
    return {"seed": seed, "v_max": v_max, "a_max": a_max, "initial_state": [float(v) for v in initial]}


def collect(
    spec: CollectSpec, *, progress: bool = True, execution: Execution = SERIAL, stats: RunStats | None = None
) -> list[dict[str, Any]]:
    """Fly and record every flight (``execution``: serially, or several at once on Ray, each graph on its
    own DDS domain); returns one summary per flight, in seed order, and writes ``collect.json`` in ``out``
    (with the run's times, also filled into ``stats`` when given). Raises :class:`JobsFailed` after the
    other flights when a flight failed twice (their bags are kept)."""
    spec.validate()
    _flight_spec(spec, spec.seed).validate()  # a flight that cannot be flown is refused before any starts
    check_graph_domains(execution)
    spec.out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    jobs = []
    for i in range(spec.flights):
        seed = spec.seed + i
        s = flight_settings(spec, seed)
        label = f"seed {seed} (v_max {s['v_max']:.1f} m/s, a_max {s['a_max']:.1f} m/s^2) -> excite_{seed:04d}.mcap"
        jobs.append(Job(label, collect_flight, (spec, seed)))
    stats = stats if stats is not None else RunStats()
    summaries = run_jobs(jobs, execution, progress=progress, title="collect: ", stats=stats)
    for summary in summaries:
        if progress and summary["left_envelope_at_s"] is not None:
            print(
                f"nnmpc collect: flight {summary['seed']} left the envelope at t = {summary['left_envelope_at_s']:.1f} s; "
                "only its ticks before are used",
                file=sys.stderr,
            )
    record = {
        "spec": {**asdict(spec), "out": str(spec.out)},
        "flights": summaries,
        "wall_s": time.monotonic() - t0,
        "execution": {**execution.describe(), **stats.describe()},
    }
    (spec.out / "collect.json").write_text(json.dumps(record, indent=1))
    return summaries


def collect_flight(spec: CollectSpec, seed: int) -> dict[str, Any]:
    """Fly and record the flight of ``seed`` (a job of :func:`collect`); its summary."""
    from nnmpc_controller.bags.reader import read_flight
    from nnmpc_controller.tools.launcher import fly

    flight = _flight_spec(spec, seed)
    fly(flight, progress=False)
    return _summary(flight_settings(spec, seed), flight.bag, read_flight(flight.bag), spec.params)


def _flight_spec(spec: CollectSpec, seed: int) -> FlightSpec:
    """The launcher's description of the flight of ``seed``."""
    from nnmpc_controller.tools.launcher import FlightSpec

    return FlightSpec(
        trajectory="random",
        controller=spec.controller,
        duration=spec.duration,
        bag=spec.out / f"excite_{seed:04d}.mcap",
        params=_node_parameters(spec, flight_settings(spec, seed)),
        vehicle=spec.vehicle,
        plant=spec.plant,
        rate_hz=spec.rate_hz,
        compose=spec.compose,
    )


def _node_parameters(spec: CollectSpec, s: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The parameters of each node for the flight drawn as ``s`` (:func:`flight_settings`)."""
    seed = s["seed"]
    return {
        "traj_gen": {
            "seed": seed,
            "v_max": s["v_max"],
            "a_max": s["a_max"],
            "yaw_amplitude": spec.yaw_amplitude,
            "f_max": spec.f_max,
            "xy_span": spec.xy_span,
            "z_center": spec.z_center,
            "z_amplitude": spec.z_amplitude,
        },
        "nnmpc_controller": {
            "input_dither_std": spec.dither,
            "input_dither_seed": seed,
            **({"model_path": str(spec.model)} if spec.model else {}),
        },
        "quad_sim": {"initial_state": s["initial_state"], **({} if spec.aerodynamics else {"A_k": 0.0})},
    }


def _summary(s: dict[str, Any], bag: Path, fl: Flight, params: QuadParams) -> dict[str, Any]:
    """What ``collect.json`` says about one recorded flight: its settings, peaks and when it left the envelope
    (saturation against the vehicle's input limits)."""
    speed = np.linalg.norm(fl.states[:, 6:9], axis=1)
    tilt = np.degrees(np.max(np.abs(fl.states[:, 3:5]), axis=1))
    left = np.flatnonzero(tilt > 60.0)
    return {
        **s,
        "bag": str(bag),
        "ticks": len(fl.t),
        "peak_speed_mps": float(speed.max()),
        "peak_tilt_deg": float(tilt.max()),
        "saturated_share": float(
            np.mean(np.any((fl.commands <= params.u_min) | (fl.commands >= params.u_max), axis=1))
        ),
        "left_envelope_at_s": float(fl.t[left[0]]) if len(left) else None,
    }
