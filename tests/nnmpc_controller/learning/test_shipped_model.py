"""The default model shipped in the package: it loads, its Jacobians are exact, and it beats the nominal model on new flights."""

from __future__ import annotations

import numpy as np
import pytest

from nnmpc_controller.analysis.harness import fly_closed_loop
from nnmpc_controller.control.models import PhysicsModel
from nnmpc_controller.controllers import make_controller
from nnmpc_controller.learning.artifact import default_model_path, load_artifact, shipped_models
from nnmpc_controller.learning.collect import CollectSpec, excitation_trajectory, flight_settings
from nnmpc_controller.learning.evaluation import open_loop_errors
from nnmpc_controller.learning.neural_ode import PAPER_HIDDEN
from numdiff import central_differences
from quad_common import QuadParams, hover_state


@pytest.fixture(scope="module")
def shipped():
    return load_artifact()


def test_the_default_model_is_the_documented_one(shipped) -> None:
    assert shipped.path == default_model_path()
    meta = shipped.meta
    assert meta["architecture"]["hidden"] == list(PAPER_HIDDEN)
    assert meta["architecture"]["structure"] == "graybox" and meta["training"]["window"] == 51
    # The 24 excitation flights, 12 with vertical excitation, and 3 rounds of 12 flown by the NNMPC (make model).
    assert meta["data"]["n_flights"] == 72 and len(meta["data"]["split"]["test"]) >= 3
    assert meta["training"]["seconds"] < 15 * 60  # trained within the budget, as recorded by train
    size = sum(p.stat().st_size for p in shipped.path.iterdir() if p.is_file())
    assert size < 3_000_000
    models = shipped_models()
    assert {"default", "graybox-l51", "graybox-l151", "blackbox-l51"} <= set(models)
    for name in ("graybox-l51", "graybox-l151", "blackbox-l51"):  # Case 2 and the structure ablation: the 24 flights
        assert load_artifact(models[name]).meta["data"]["n_flights"] == 24, name


def states_in_the_envelope(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.zeros((n, 12))
    x[:, 0:3] = rng.uniform(-5, 5, (n, 3))
    x[:, 3:5] = rng.uniform(-0.4, 0.4, (n, 2))
    x[:, 5] = rng.uniform(-0.4, 0.4, n)
    x[:, 6:9] = rng.uniform(-4, 4, (n, 3))
    x[:, 9:12] = rng.uniform(-1, 1, (n, 3))
    return x, rng.uniform(2, 8, (n, 4))


def test_shipped_model_jacobians_match_finite_differences_to_1e_5(shipped) -> None:
    model = shipped.model
    xs, us = states_in_the_envelope(8)
    xs = np.vstack([hover_state((0, 0, 3)), xs])
    us = np.vstack([np.full(4, QuadParams().hover_input), us])
    a, b = model.jacobians(xs, us)
    for x, u, a_i, b_i in zip(xs, us, a, b):
        fd = np.concatenate(central_differences(model.f, x, u), 1)
        analytic = np.concatenate([a_i, b_i], 1)
        assert np.abs(analytic - fd).max() <= 1e-5 * np.abs(fd).max()


def test_shipped_model_predicts_new_flights_3x_better_than_the_nominal_model(shipped) -> None:
    """Flights it never saw (seeds 1000+, the collect settings): 1 s open-loop position error at least 3x lower."""
    params = QuadParams()
    spec = CollectSpec(out=default_model_path())
    flights = []
    for seed in (1000, 1001, 1002):
        s = flight_settings(spec, seed)
        traj = excitation_trajectory(spec, seed, s["v_max"], s["a_max"])
        log = fly_closed_loop(
            make_controller("geometric", params),
            traj,
            30.0,
            params,
            initial_state=np.array(s["initial_state"]),
            dither_std=spec.dither,
            dither_seed=seed,
        )
        flights.append(log)  # the harness's flight is the record training and evaluation read
    neural = open_loop_errors(shipped.model, flights, (1.0,), substeps=shipped.substeps, stride=2)
    nominal = open_loop_errors(PhysicsModel(params.aero_off), flights, (1.0,), substeps=20, stride=2)
    ratio = nominal["position"]["1"]["mean"] / neural["position"]["1"]["mean"]
    assert ratio >= 3.0, (neural["position"]["1"], nominal["position"]["1"])


PAPER_MODELS = ("default", "graybox-l51", "graybox-l151", "blackbox-l51")


def test_every_paper_model_was_trained_on_the_paper_vehicle_and_refuses_another():
    from nnmpc_controller.controllers import ControllerOptions, make_controller
    from nnmpc_controller.errors import ModelArtifactError
    from nnmpc_controller.learning.artifact import load_artifact, shipped_models
    from quad_common import load_vehicle

    paper, crazyflie = load_vehicle("paper"), load_vehicle("crazyflie")
    models = shipped_models()
    assert set(models) == {*PAPER_MODELS, "hummingbird-rotorpy"}  # the Hummingbird's: test_shipped_hummingbird.py
    for name in PAPER_MODELS:
        loaded = load_artifact(models[name], vehicle=paper)
        assert loaded.vehicle["hash"] == paper.content_hash(), name
        assert loaded.vehicle_record() == paper
        with pytest.raises(ModelArtifactError) as info:
            load_artifact(models[name], vehicle=crazyflie)
        assert "'paper'" in str(info.value) and "'crazyflie'" in str(info.value), name
    with pytest.raises(ModelArtifactError):
        make_controller("nnmpc", crazyflie.to_quad_params(), 0.01, ControllerOptions(vehicle=crazyflie))


def test_an_artifact_without_a_vehicle_entry_is_the_paper_s(tmp_path):
    import json
    import shutil

    from nnmpc_controller.learning.artifact import default_model_path, load_artifact
    from quad_common import load_vehicle

    old = tmp_path / "old"
    shutil.copytree(default_model_path(), old)
    meta = json.loads((old / "model.json").read_text())
    del meta["vehicle"]
    (old / "model.json").write_text(json.dumps(meta))
    assert load_artifact(old, vehicle=load_vehicle("paper")).vehicle["name"] == "paper"
