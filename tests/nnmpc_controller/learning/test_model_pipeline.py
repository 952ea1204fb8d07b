"""collect -> train -> eval-model through the real CLI: graph flights recorded to MCAP, a model folder, its evaluation.

Three short excitation flights go through the ROS 2 graph (lockstep, DDS,
recorder); a small model is trained on them for a few seconds; the
evaluation must find zero error for the true model (the simulator's own
dynamics on the recorded states and inputs) and a finite one for the rest.
"""

from __future__ import annotations

import functools
import json
import operator
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nnmpc_controller.analysis.harness import fly_closed_loop
from nnmpc_controller.bags.reader import read_flight
from nnmpc_controller.controllers import make_controller
from nnmpc_controller.learning.artifact import load_artifact
from nnmpc_controller.learning.collect import CollectSpec, excitation_trajectory, flight_settings
from nnmpc_controller.learning.dataset import load_flights, segments
from quad_common import QuadParams

pytestmark = pytest.mark.graph  # flies through the ROS 2 graph (processes and DDS); `make test-fast` leaves it out

NNMPC = str(Path(sys.executable).parent / "nnmpc")
DURATION = 8.0


def run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([NNMPC, *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    root = tmp_path_factory.mktemp("pipeline")
    data, model, ev = root / "bags", root / "model", root / "eval"
    col = run("collect", "--out", str(data), "--flights", "3", "--seed", "5", "--duration", str(DURATION), "--quiet")
    assert col.returncode == 0, col.stderr
    tr = run(
        "train",
        "--data",
        str(data),
        "--out",
        str(model),
        "--hidden",
        "16",
        "16",
        "--window",
        "11",
        "--warm-start-steps",
        "200",
        "--max-epochs",
        "4",
        "--max-minutes",
        "0.5",
        "--threads",
        "1",
        "--quiet",
    )
    assert tr.returncode == 0, tr.stderr
    em = run("eval-model", "--model", str(model), "--data", str(data), "--out", str(ev))
    assert em.returncode == 0, em.stderr
    return {"data": data, "model": model, "eval": ev, "collect": col, "train": tr, "eval_out": em}


def test_collect_records_one_bag_per_flight_with_its_settings(pipeline) -> None:
    bags = sorted(pipeline["data"].glob("*.mcap"))
    assert [b.name for b in bags] == ["excite_0005.mcap", "excite_0006.mcap", "excite_0007.mcap"]
    record = json.loads((pipeline["data"] / "collect.json").read_text())
    assert [f["seed"] for f in record["flights"]] == [5, 6, 7]
    for f in record["flights"]:
        assert f["ticks"] == round(DURATION / 0.1)
        assert 6.0 <= f["v_max"] <= 10.0 and 3.0 <= f["a_max"] <= 6.0


def test_recorded_commands_are_the_seeded_dithered_baseline(pipeline) -> None:
    """The graph flight's commands equal the in-process loop's with the same seed and dither."""
    spec = CollectSpec(out=pipeline["data"])
    settings = flight_settings(spec, 6)
    params = QuadParams()
    trajectory = excitation_trajectory(spec, 6, settings["v_max"], settings["a_max"])
    log = fly_closed_loop(
        make_controller("geometric", params),
        trajectory,
        DURATION,
        params,
        initial_state=np.array(settings["initial_state"]),
        dither_std=spec.dither,
        dither_seed=6,
    )
    flight = read_flight(pipeline["data"] / "excite_0006.mcap")
    assert np.abs(flight.commands - log.commands).max() < 1e-6
    undithered = fly_closed_loop(
        make_controller("geometric", params),
        trajectory,
        DURATION,
        params,
        initial_state=np.array(settings["initial_state"]),
    )
    assert np.std(log.commands - undithered.commands) > 0.1  # the dither is really there


def test_dataset_from_bags_has_every_transition(pipeline) -> None:
    flights = load_flights([pipeline["data"]])
    assert len(flights) == 3
    for fl in flights:
        assert len(segments(fl)) == 1
        t, states, inputs = segments(fl)[0]
        assert len(states) == round(DURATION / 0.1) and inputs.shape == (len(states) - 1, 4)
        assert np.allclose(np.diff(t), 0.1)


def test_model_folder_is_complete_and_loads(pipeline) -> None:
    loaded = load_artifact(pipeline["model"])
    meta = loaded.meta
    assert meta["architecture"]["hidden"] == [16, 16] and meta["training"]["window"] == 11
    split = meta["data"]["split"]
    assert sorted(functools.reduce(operator.iadd, split.values(), [])) == sorted(
        str(p) for p in sorted(pipeline["data"].glob("*.mcap"))
    )
    assert len(meta["data"]["fingerprint_sha256"]) == 64
    assert meta["metrics"]["errors"]["true"]["position"]["1"]["mean"] < 1e-6  # stored by train's test evaluation
    assert (pipeline["model"] / "checkpoints" / "checkpoint.pt").is_file()
    assert (pipeline["model"] / "eval" / "eval.json").is_file()


def test_fine_tuning_keeps_the_split_of_the_model_it_starts_from(pipeline) -> None:
    """`nnmpc train --init`: every flight the starting model knew keeps its role (found by its arrays' hash), and
    the new model records its split by hash for the next round."""
    tuned = pipeline["model"].parent / "tuned"
    out = run(
        "train",
        "--init",
        str(pipeline["model"]),
        "--curriculum",
        "--data",
        str(pipeline["data"]),
        "--out",
        str(tuned),
        "--hidden",
        "16",
        "16",
        "--window",
        "11",
        "--max-epochs",
        "1",
        "--threads",
        "1",
        "--split-seed",
        "7",  # a redrawn split would differ; the kept one cannot
        "--quiet",
    )
    assert out.returncode == 0, out.stderr
    start, after = (load_artifact(p).meta["data"] for p in (pipeline["model"], tuned))
    assert {k: sorted(v) for k, v in after["split"].items()} == {k: sorted(v) for k, v in start["split"].items()}
    by_name = start["per_flight_sha256"]
    for role, names in start["split"].items():
        assert sorted(after["split_sha256"][role]) == sorted(by_name[Path(n).name] for n in names)
    assert load_artifact(tuned).meta["history"][0]["init"] == str(pipeline["model"])


def test_the_model_records_the_vehicle_its_bags_flew_and_refuses_another(pipeline) -> None:
    from nnmpc_controller.controllers import ControllerOptions
    from nnmpc_controller.errors import ModelArtifactError
    from quad_common import load_vehicle

    paper, hummingbird = load_vehicle("paper"), load_vehicle("hummingbird")
    assert read_flight(pipeline["data"] / "excite_0005.mcap").meta["vehicle_hash"] == paper.content_hash()
    loaded = load_artifact(pipeline["model"])
    assert loaded.vehicle == {"name": "paper", "hash": paper.content_hash(), "source": "paper"}
    assert loaded.meta["plant"] == "builtin"
    options = ControllerOptions(model=str(pipeline["model"]), vehicle=hummingbird)
    with pytest.raises(ModelArtifactError) as info:
        make_controller("nnmpc", hummingbird.to_quad_params(), 0.01, options)
    assert "'paper'" in str(info.value) and "'hummingbird'" in str(info.value)
    out = run(
        "train",
        "--data",
        str(pipeline["data"]),
        "--out",
        str(pipeline["model"].parent / "x"),
        "--vehicle",
        "hummingbird",
        "--max-epochs",
        "1",
        "--quiet",
    )
    assert out.returncode == 1 and "--vehicle 'hummingbird'" in out.stderr and "'paper'" in out.stderr


def test_eval_model_true_model_has_zero_error_and_outputs_are_consistent(pipeline) -> None:
    metrics = json.loads((pipeline["eval"] / "eval.json").read_text())
    errors = metrics["errors"]
    for group in ("position", "attitude", "velocity", "rates"):
        for h in ("0.5", "1", "2", "3"):
            assert errors["true"][group][h]["max"] < 1e-6, (group, h)  # the simulator's own model on its own data
            assert errors["nominal"][group][h]["mean"] > 0.0
            assert np.isfinite(errors["neural"][group][h]["mean"])
    # drag makes the nominal model's 1 s position error grow with the horizon
    nominal = [errors["nominal"]["position"][h]["mean"] for h in ("0.5", "1", "2", "3")]
    assert nominal == sorted(nominal)
    assert sorted(Path(b).name for b in metrics["bags_seen_in_training"]) == sorted(
        Path(n).name for k in ("train", "validation") for n in load_artifact(pipeline["model"]).meta["data"]["split"][k]
    )
    assert "WARNING" in pipeline["eval_out"].stderr  # it was told about those bags
    for name in (
        "prediction_position",
        "prediction_attitude",
        "prediction_velocity",
        "prediction_rates",
        "loss",
        "error_vs_horizon",
    ):
        png = pipeline["eval"] / f"{name}.png"
        assert png.is_file() and png.stat().st_size > 10_000, name
    assert "1 s position error, nominal / neural" in pipeline["eval_out"].stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (("train", "--data", "/nonexistent/bags", "--out", "OUT"), "no such bag or folder"),
        (("train", "--data", "DATA/excite_0005.mcap", "DATA/excite_0006.mcap", "--out", "OUT"), "at least 3"),
        (("train", "--data", "DATA", "DATA/excite_0005.mcap", "--out", "OUT"), "the same flight as"),
        (("train", "--data", "DATA", "COPY", "--out", "OUT"), "given twice, or a copy"),
        (("train", "--data", "DATA", "--out", "OUT", "--structure", "whitebox"), "invalid choice"),
        (("train", "--data", "DATA", "--out", "OUT", "--window", "1"), "window"),
        (("train", "--data", "DATA", "--out", "OUT", "--window", "500"), "no window of 500 ticks fits"),
        (("train", "--data", "DATA", "--out", "DATA/collect.json"), "exists and is not a folder"),
        (("train", "--data", "DATA/collect.json", "DATA", "--out", "OUT"), "not an MCAP file"),
        (("eval-model", "--model", "/nonexistent/model", "--data", "DATA", "--out", "OUT"), "no such folder"),
        (("eval-model", "--model", "DATA", "--data", "DATA", "--out", "OUT"), "model.json is missing"),
        (("eval-model", "--model", "MODEL", "--data", "DATA", "--out", "OUT", "--stride", "0"), "--stride 0"),
        (
            ("eval-model", "--model", "MODEL", "--data", "DATA", "--out", "DATA/collect.json"),
            "exists and is not a folder",
        ),
        (("collect", "--out", "OUT", "--flights", "0"), "need at least 1"),
        (("collect", "--out", "OUT", "--controller", "nope"), "--controller 'nope': unknown"),
        (("collect", "--out", "OUT", "--model", "models/mine"), "controller 'geometric' flies no learned model"),
        (("collect", "--out", "OUT", "--z-center", "3", "--z-amplitude", "4"), "above the ground"),
    ],
)
def test_cli_errors_name_the_problem(pipeline, tmp_path, args, message) -> None:
    copy = tmp_path / "copy"
    copy.mkdir()
    (copy / "renamed.mcap").write_bytes((pipeline["data"] / "excite_0007.mcap").read_bytes())
    subs = {
        "DATA": str(pipeline["data"]),
        "MODEL": str(pipeline["model"]),
        "OUT": str(tmp_path / "out"),
        "COPY": str(copy),
    }
    args = tuple(subs.get(a, a) if a in subs else a.replace("DATA", subs["DATA"]) for a in args)
    proc = run(*args, *(("--quiet",) if args[0] in ("train", "collect") else ()))
    assert proc.returncode == 1 or (proc.returncode == 2 and "invalid choice" in proc.stderr), proc.stderr
    assert message in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
