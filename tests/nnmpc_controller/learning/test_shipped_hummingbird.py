"""The shipped model of RotorPy's Hummingbird on RotorPy's plant (``models/hummingbird-rotorpy``, ``make
model-hummingbird``): found by vehicle and plant, refused on another vehicle, better than the nominal model on
flights it never saw, and a short point of the speed sweep, all flown in process on RotorPy's plant."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nnmpc_controller.analysis.harness import fly_closed_loop
from nnmpc_controller.analysis.speed_sweep import SweepSpec, run_speed_sweep
from nnmpc_controller.control.models import PhysicsModel
from nnmpc_controller.controllers import ControllerOptions, make_controller
from nnmpc_controller.errors import ModelArtifactError
from nnmpc_controller.learning.artifact import default_model_path, load_artifact, shipped_models
from nnmpc_controller.learning.collect import CollectSpec, excitation_trajectory, flight_settings
from nnmpc_controller.learning.evaluation import open_loop_errors
from nnmpc_controller.learning.motor_lag import lagged_flight
from quad_common import load_vehicle
from quad_sim.simulator import SimConfig, make_plant

RATE_HZ = 100.0
FLIGHT_S = 15.0


@pytest.fixture(scope="module")
def hummingbird():
    return load_vehicle("hummingbird")


@pytest.fixture(scope="module")
def shipped(hummingbird):
    return load_artifact(default_model_path(hummingbird, "rotorpy"), vehicle=hummingbird)


def test_the_hummingbird_s_model_is_found_by_its_vehicle_and_plant(shipped, hummingbird) -> None:
    meta = shipped.meta
    assert shipped.path == shipped_models()["hummingbird-rotorpy"]
    assert meta["plant"] == "rotorpy" and shipped.vehicle["name"] == "hummingbird"
    assert shipped.vehicle["hash"] == hummingbird.content_hash()
    assert shipped.dt == pytest.approx(1.0 / RATE_HZ, abs=1e-12)
    # make model-hummingbird: 24 excitation flights of the geometric baseline and 12 flown by the NNMPC
    # then 12 more NNMPC flights, 6 NNMPC and 8 rotorpy-se3 flights on fast circles and lemniscates
    assert meta["data"]["n_flights"] == 62
    assert sum(p.stat().st_size for p in shipped.path.iterdir() if p.is_file()) < 3_000_000
    # the vehicle's only model, on the builtin plant too; the paper's vehicle keeps the paper's model
    assert default_model_path(hummingbird, "builtin") == shipped.path
    assert default_model_path(load_vehicle("paper"), "rotorpy") == default_model_path()


def test_fine_tuning_it_keeps_its_split_and_refuses_another_vehicle_or_input_lag(
    shipped, hummingbird, tmp_path
) -> None:
    import json
    import shutil

    from nnmpc_controller.errors import DatasetError
    from nnmpc_controller.learning.artifact import vehicle_identity
    from nnmpc_controller.learning.training import _init_split

    mine = vehicle_identity(hummingbird)
    roles = _init_split(str(shipped.path), mine, "rotorpy", hummingbird.motor_time_constant)
    data = shipped.meta["data"]
    assert len(roles) == data["n_flights"] == 62
    assert {role: sorted(h for h, r in roles.items() if r == role) for role in data["split"]} == {
        role: sorted(hashes) for role, hashes in data["split_sha256"].items()
    }
    # a model.json from before split_sha256 is read by file name, and refused where two of its bags share one
    # (the shapes flown by the NNMPC and by rotorpy-se3 are both circle_7.0.mcap, ...)
    old = tmp_path / "old"
    shutil.copytree(shipped.path, old)
    meta = json.loads((old / "model.json").read_text())
    del meta["data"]["split_sha256"]
    (old / "model.json").write_text(json.dumps(meta))
    by_name = load_artifact(old).split_hashes()  # each name through per_flight_sha256, which has 56 entries for 62
    assert {r: len(h) for r, h in by_name.items()} == {r: len(n) for r, n in data["split"].items()}
    assert len({h for hashes in by_name.values() for h in hashes}) == len(data["per_flight_sha256"]) == 56
    with pytest.raises(DatasetError, match=r"does not tell which data flight .* was"):
        _init_split(str(old), mine, "rotorpy", hummingbird.motor_time_constant)
    with pytest.raises(DatasetError, match=r"learned vehicle 'hummingbird'.*fly 'paper'"):
        _init_split(str(shipped.path), vehicle_identity(load_vehicle("paper")), "builtin", 0.0)
    with pytest.raises(DatasetError, match=r"plant rotorpy, but .* on plant builtin"):
        _init_split(str(shipped.path), mine, "builtin", 0.0)
    with pytest.raises(DatasetError, match=r"motor lag of 0\.005 s, these flights' through 0\.0 s"):
        _init_split(str(shipped.path), mine, "rotorpy", 0.0)


def test_a_model_is_refused_on_the_other_vehicle_both_ways(shipped, hummingbird) -> None:
    paper = load_vehicle("paper")
    with pytest.raises(ModelArtifactError) as info:
        load_artifact(shipped.path, vehicle=paper)
    assert "'hummingbird'" in str(info.value) and "'paper'" in str(info.value)
    with pytest.raises(ModelArtifactError) as info:
        make_controller(
            "nnmpc",
            hummingbird.to_quad_params(),
            1.0 / RATE_HZ,
            ControllerOptions(model=str(default_model_path()), vehicle=hummingbird, plant="rotorpy"),
        )
    assert "'paper'" in str(info.value) and "'hummingbird'" in str(info.value)
    crazyflie = load_vehicle("crazyflie")  # no shipped model learned it: refused, naming it and what is shipped
    with pytest.raises(ModelArtifactError, match=r"no shipped model learned vehicle 'crazyflie'.*hummingbird-rotorpy"):
        make_controller("nnmpc", crazyflie.to_quad_params(), 0.01, ControllerOptions(vehicle=crazyflie))


def test_the_nnmpc_flies_the_hummingbird_s_model_by_default(shipped, hummingbird) -> None:
    ctrl = make_controller(
        "nnmpc", hummingbird.to_quad_params(), 1.0 / RATE_HZ, ControllerOptions(vehicle=hummingbird, plant="rotorpy")
    )
    assert ctrl.model_id == shipped.model_id


def test_the_shipped_model_predicts_new_rotorpy_flights_3x_better_than_the_nominal_model(shipped) -> None:
    """Seeds 1000+ (never collected; training used 0-23, 200-211 and 300-311), flown in process on RotorPy's plant with
    aerodynamics and motor lag, with make model-hummingbird's excitation settings: 1 s open-loop position error.

    The bound is the issue's 3x; on the 4 held-out bags of make model-hummingbird it is 68x (the graybox model
    shipped before: 18.9x)."""
    params = load_vehicle("hummingbird").to_quad_params()
    spec = CollectSpec(
        out=shipped.path, vehicle="hummingbird", plant="rotorpy", rate_hz=RATE_HZ, v_max=(8.0, 20.0), a_max=(6.0, 16.0)
    )
    flights = []
    for seed in (1000, 1001):
        s = flight_settings(spec, seed)
        start = np.array(s["initial_state"])
        log = fly_closed_loop(
            make_controller("geometric", params, 1.0 / RATE_HZ),
            excitation_trajectory(spec, seed, s["v_max"], s["a_max"]),
            FLIGHT_S,
            params,
            dt=1.0 / RATE_HZ,
            initial_state=start,
            plant=make_plant("rotorpy", "hummingbird", params, SimConfig(), start),
            dither_std=spec.dither,
            dither_seed=seed,
        )
        assert len(log.t) == round(FLIGHT_S * RATE_HZ)
        # both models get the inputs the learned one trained on: each tick's mean thrust through the motor lag
        flights.append(lagged_flight(dataclasses.replace(log, meta={"plant": "rotorpy"}), shipped.input_lag_s))
    assert shipped.input_lag_s == load_vehicle("hummingbird").motor_time_constant == 0.005
    neural = open_loop_errors(shipped.model, flights, (1.0,), substeps=shipped.substeps, stride=5)
    nominal = open_loop_errors(PhysicsModel(params.aero_off), flights, (1.0,), substeps=10, stride=5)
    ratio = nominal["position"]["1"]["mean"] / neural["position"]["1"]["mean"]
    assert ratio >= 3.0, (neural["position"]["1"], nominal["position"]["1"])


def test_a_sweep_point_the_nnmpc_tracks_the_4_m_s_circle_better_than_rotorpy_s_controller(shipped) -> None:
    """One cell of the README's sweep, shortened to 10 s (the metric is over 5-10 s): the shipped model on
    RotorPy's plant at 100 Hz, no fallback tick, and the issue's targets at this point as bounds: below
    rotorpy-se3 (flown here), and 50 % below nmpc-nominal's 0.147 m measured at this point in the README's
    sweep (not flown here: IPOPT takes 11-17 ms a tick). The NNMPC measured 0.0011 m there, rotorpy-se3 0.26 m."""
    spec = SweepSpec(
        vehicle="hummingbird",
        plant="rotorpy",
        rate_hz=RATE_HZ,
        controllers=("nnmpc", "rotorpy-se3"),
        shapes=("circle",),
        speeds=(4.0,),
        duration=10.0,
    )
    results = run_speed_sweep(spec, progress=False, log=lambda _: None)
    cells = {c: results["flights"]["circle"][c]["4"] for c in spec.controllers}
    nnmpc, se3 = cells["nnmpc"], cells["rotorpy-se3"]
    assert not nnmpc["lost"] and not se3["lost"]
    assert nnmpc["fallback_ticks"] == 0
    assert nnmpc["rmse_after_5s_m"] < 0.5 * se3["rmse_after_5s_m"], cells
    assert nnmpc["rmse_after_5s_m"] < 0.5 * 0.147, cells
