"""``nnmpc train --sweep``: a grid of training settings as trials, serially and on Ray Tune, the best kept.

The sweep file is checked before anything runs (every problem named). Then four excitation flights go through
the ROS 2 graph (``nnmpc collect``) and a 4-trial grid of small models trains on them through the real CLI,
serially and on 2 Ray workers: every trial's figures are the same in both, bit for bit; the best is the trial
with the lowest 1 s validation error, recomputed here from its own model folder; only the best is evaluated on
the test flights. A trial that cannot train is reported by name while the rest complete.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import uuid
from dataclasses import replace
from pathlib import Path

import pytest

from marked import cmdline, ctrl_c_when, left_running, marked_pids
from nnmpc_controller.learning.artifact import load_artifact
from nnmpc_controller.learning.evaluation import open_loop_errors
from nnmpc_controller.learning.sweep import (
    METRIC,
    VALIDATION_STRIDE,
    SweepSpec,
    expected_work,
    load_sweep,
    trial_label,
)
from nnmpc_controller.learning.training import TrainConfig, training_data
from quad_common.errors import ConfigError

NNMPC = str(Path(sys.executable).parent / "nnmpc")
BASE = {
    "hidden": [16, 16],
    "window": 11,
    "curriculum": [],
    "warm_start_steps": 100,
    "max_epochs": 2,
    "max_minutes": 2,  # never reached: the trials end by max_epochs, so their figures do not depend on speed
}


def run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([NNMPC, *args], capture_output=True, text=True, timeout=timeout)


def test_the_grid_s_trials_in_order_with_the_shared_settings() -> None:
    spec = SweepSpec({"learning_rate": ("1e-3", 3e-3), "hidden": ([8], [16, 16])}, {"max_epochs": 5})
    trials = spec.trials()
    assert [trial_label(s) for s, _ in trials] == [
        "learning_rate=0.001, hidden=8",
        "learning_rate=0.001, hidden=16x16",
        "learning_rate=0.003, hidden=8",
        "learning_rate=0.003, hidden=16x16",
    ]
    # YAML 1.1 reads 1e-3 as a string: it is the float the setting takes
    assert trials[1][1] == TrainConfig(learning_rate=1e-3, hidden=(16, 16), max_epochs=5, threads=1)
    assert {c.threads for _, c in trials} == {1}  # a trial per CPU unless base says otherwise


@pytest.mark.parametrize(
    ("grid", "base", "message"),
    [
        ({}, {}, "grid: empty"),
        ({"lerning_rate": [1e-3]}, {}, "grid: unknown training setting.s. lerning_rate"),
        ({"window": [11]}, {"pacience": 3}, "base: unknown training setting.s. pacience"),
        ({"threads": [1, 2]}, {}, "grid: threads cannot vary"),
        ({"init": ["a", "b"]}, {}, "grid: init cannot vary"),
        ({"window": []}, {}, "grid: window: no values"),
        ({"window": [11, 11]}, {}, "grid: window: a value is given twice"),
        ({"window": [11, 1]}, {}, r"trial 1 \(window=1\): training setting\(s\) out of range: window=1"),
        ({"hidden": [[16, "x"]]}, {}, "hidden: \\[16, 'x'\\] is not a list of integers"),
        ({"learning_rate": ["fast"]}, {}, "learning_rate: 'fast' is not a number"),
        ({"window": [11.5]}, {}, "window: 11.5 is not an integer"),
        ({"window": [11]}, {"max_epochs": True}, "max_epochs: True is not an integer"),
        ({"structure": [3]}, {}, "structure: 3 is not a string"),
    ],
)
def test_a_bad_sweep_is_refused_by_name_before_anything_runs(grid: dict, base: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        SweepSpec({k: tuple(v) for k, v in grid.items()}, base)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (None, "cannot read it"),
        ("grid: [unclosed", "not YAML or JSON"),
        ("- 1\n- 2", "need a mapping with 'grid'"),
        ("base: {}\nextra: 1\ngrid: {window: [11]}", "need a mapping with 'grid'"),
        ("grid: {window: 11}", "grid: need a mapping of settings to lists"),
        ("base: [1]\ngrid: {window: [11]}", "base: need a mapping"),
    ],
)
def test_a_bad_sweep_file_is_refused_by_name(tmp_path: Path, text: str | None, message: str) -> None:
    path = tmp_path / "sweep.yaml"
    if text is not None:
        path.write_text(text)
    with pytest.raises(ConfigError, match=message) as info:
        load_sweep(path)
    assert str(path) in str(info.value)


def test_the_readme_s_example_sweep_loads() -> None:
    spec = load_sweep(Path(__file__).resolve().parents[3] / "docs" / "sweep_example.yaml")
    assert [trial_label(s) for s, _ in spec.trials()] == [
        "learning_rate=0.001, window=21",
        "learning_rate=0.001, window=51",
        "learning_rate=0.004, window=21",
        "learning_rate=0.004, window=51",
    ]
    assert {(c.stride, c.curriculum, c.max_epochs, c.threads) for _, c in spec.trials()} == {(20, (), 2, 1)}


def test_the_longest_trials_are_expected_to_cost_the_most() -> None:
    """The work of an epoch grows with the window and the network and falls with the stride; epochs multiply it."""
    base = TrainConfig(window=21, stride=20, max_epochs=2, hidden=(64, 64))
    assert expected_work(replace(base, window=51)) == pytest.approx(expected_work(base) * 51 / 21)
    assert expected_work(replace(base, stride=10)) == pytest.approx(expected_work(base) * 2)
    assert expected_work(replace(base, max_epochs=6)) == pytest.approx(expected_work(base) * 3)
    assert expected_work(replace(base, hidden=(128, 128))) > 2 * expected_work(base)


def test_a_json_sweep_file_loads(tmp_path: Path) -> None:
    path = tmp_path / "sweep.json"
    path.write_text(json.dumps({"base": {"max_epochs": 3}, "grid": {"window": [11, 21]}}))
    assert [c.window for _, c in load_sweep(path).trials()] == [11, 21]


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("sweep")
    data = root / "bags"
    col = run("collect", "--out", str(data), "--flights", "4", "--seed", "5", "--duration", "12", "--quiet")
    assert col.returncode == 0, col.stderr
    grid = root / "grid.yaml"
    grid.write_text(json.dumps({"base": BASE, "grid": {"learning_rate": [1e-3, 3e-3], "seed": [0, 1]}}))
    serial = run("train", "--data", str(data), "--out", str(root / "serial"), "--sweep", str(grid), "--quiet")
    parallel = run(
        "train", "--data", str(data), "--out", str(root / "ray"), "--sweep", str(grid), "--workers", "2", "--quiet"
    )
    assert serial.returncode == 0, serial.stderr
    assert parallel.returncode == 0, parallel.stderr
    return {"root": root, "data": data, "grid": grid, "serial": serial, "parallel": parallel}


def _report(folder: Path) -> dict:
    return json.loads((folder / "sweep.json").read_text())


def _figures(report: dict) -> list[dict]:
    """Each trial's result, its training time aside (the only figure that depends on the machine)."""
    return [{k: v for k, v in t["result"].items() if k != "training_s"} for t in report["trials"]]


@pytest.mark.graph
@pytest.mark.timeout(600)
def test_trials_on_two_ray_workers_equal_the_serial_ones(sweeps: dict) -> None:
    serial, ray = _report(sweeps["root"] / "serial"), _report(sweeps["root"] / "ray")
    assert _figures(ray) == _figures(serial)
    assert [t["name"] for t in serial["trials"]] == [
        "learning_rate=0.001, seed=0",
        "learning_rate=0.001, seed=1",
        "learning_rate=0.003, seed=0",
        "learning_rate=0.003, seed=1",
    ]
    assert {t["result"]["stopped"] for t in serial["trials"]} == {"max_epochs"}
    assert ray["best"] == serial["best"] and ray["ranking"] == serial["ranking"]
    for run_name in ("serial", "ray"):
        best = sweeps["root"] / run_name / "best"
        assert (best / "weights.pt").read_bytes() == (sweeps["root"] / "serial" / "best" / "weights.pt").read_bytes()
    assert serial["execution"]["engine"] == "serial" and ray["execution"] == {**ray["execution"], "engine": "ray"}
    # Tune's experiment folder: a trial each, with its reported figures
    tune = sweeps["root"] / "ray" / "tune"
    assert sorted(p.name for p in tune.glob("job_*")) == [f"job_{i:03d}" for i in range(4)]
    assert not (sweeps["root"] / "serial" / "tune").exists()


@pytest.mark.graph
@pytest.mark.timeout(600)
def test_the_best_trial_has_the_lowest_validation_error_recomputed_from_its_own_folder(sweeps: dict) -> None:
    report = _report(sweeps["root"] / "serial")
    data = training_data([sweeps["data"]])
    assert report["data"]["flights"] == data.split.names()
    recomputed = []
    for trial in report["trials"]:
        loaded = load_artifact(Path(trial["folder"]))
        assert loaded.meta["training"]["learning_rate"] == trial["settings"]["learning_rate"]
        assert loaded.meta["training"]["seed"] == trial["settings"]["seed"]
        errors = open_loop_errors(loaded.model, data.split.validation, (1.0,), substeps=1, stride=VALIDATION_STRIDE)
        recomputed.append(errors["position"]["1"]["mean"])
        assert trial["result"][METRIC] == pytest.approx(recomputed[-1], rel=1e-9)
    best = min(range(len(recomputed)), key=lambda i: (recomputed[i], i))
    assert report["best"]["trial"] == best and report["ranking"][0] == best
    assert sorted(recomputed) == [recomputed[i] for i in report["ranking"]]
    # only the best is evaluated on the test flights (no choice saw them), and it is the trial's model
    best_folder = sweeps["root"] / "serial" / "best"
    assert "errors" in load_artifact(best_folder).meta.get("metrics", {})
    assert not (Path(report["trials"][best]["folder"]) / "eval").exists()
    assert (best_folder / "weights.pt").read_bytes() == (
        Path(report["trials"][best]["folder"]) / "weights.pt"
    ).read_bytes()


@pytest.mark.graph
@pytest.mark.timeout(600)
def test_a_trial_that_cannot_train_is_reported_by_name_and_the_rest_complete(sweeps: dict, tmp_path: Path) -> None:
    grid = tmp_path / "grid.yaml"
    grid.write_text(json.dumps({"base": {**BASE, "curriculum": []}, "grid": {"window": [11, 5000]}}))
    out = tmp_path / "out"
    res = run("train", "--data", str(sweeps["data"]), "--out", str(out), "--sweep", str(grid), "--quiet")
    assert res.returncode == 1, res.stderr
    assert "1 of 2 jobs failed" in res.stderr and "window=5000: failed 2 times" in res.stderr
    report = _report(out)
    assert report["best"]["trial"] == 0 and report["trials"][0]["result"][METRIC] > 0
    assert "no window of 5000 ticks fits" in report["trials"][1]["error"] and "result" not in report["trials"][1]
    assert (out / "best" / "weights.pt").exists()


@pytest.mark.graph
@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--lr", "0.1"], "--sweep: --lr: set it in the sweep file's base"),
        (["--threads", "3", "--max-epochs", "3"], "--sweep: --max-epochs, --threads: set it"),
    ],
)
def test_training_options_beside_a_sweep_are_refused(sweeps: dict, tmp_path: Path, extra: list, message: str) -> None:
    res = run(
        "train", "--data", str(sweeps["data"]), "--out", str(tmp_path / "o"), "--sweep", str(sweeps["grid"]), *extra
    )
    assert res.returncode == 2 and message in res.stderr, res.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.graph
def test_workers_without_a_sweep_and_a_second_sweep_into_the_same_folder_are_refused(sweeps: dict) -> None:
    res = run("train", "--data", str(sweeps["data"]), "--out", str(sweeps["root"] / "m"), "--workers", "2")
    assert res.returncode == 2 and "--workers and --ray-address run the trials of --sweep" in res.stderr
    again = run(
        "train", "--data", str(sweeps["data"]), "--out", str(sweeps["root"] / "serial"), "--sweep", str(sweeps["grid"])
    )
    assert again.returncode == 2 and "already holds a sweep" in again.stderr


@pytest.mark.graph
@pytest.mark.timeout(300)
def test_ctrl_c_stops_a_tune_sweep_and_leaves_no_ray_process(sweeps: dict, tmp_path: Path) -> None:
    mark = uuid.uuid4().hex
    grid = tmp_path / "long.yaml"
    long = {**BASE, "max_epochs": 400, "patience": 400, "max_minutes": 5}
    grid.write_text(json.dumps({"base": long, "grid": {"seed": [0, 1]}}))
    args = [NNMPC, "train", "--data", str(sweeps["data"]), "--out", str(tmp_path / "o"), "--sweep", str(grid)]
    proc = subprocess.Popen(
        [*args, "--workers", "2", "--quiet"],
        env={**os.environ, "NNMPC_TEST_MARK": mark},
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )

    def both_training() -> bool:
        return sum(b"ImplicitFunc" in cmdline(p) for p in marked_pids(mark)) >= 2

    err = ctrl_c_when(proc, both_training, "two trials", settle_s=1.0)
    assert proc.returncode == 130, err[-3000:]
    assert "interrupted" in err
    left = left_running(mark, wait_s=20.0)
    assert not left, f"left running after Ctrl-C: {left}"
    assert not (tmp_path / "o" / "sweep.json").exists()  # nothing claims to be a finished sweep
