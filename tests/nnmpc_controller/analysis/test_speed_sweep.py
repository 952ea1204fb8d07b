"""The speed sweep: each cell is the flight it names (recomputed independently), and bad specs are refused."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nnmpc_controller.analysis.harness import fly_closed_loop
from nnmpc_controller.analysis.metrics import tracking_rmse
from nnmpc_controller.analysis.speed_sweep import SweepSpec, format_sweep_table, run_speed_sweep
from nnmpc_controller.controllers import make_controller
from quad_common import load_vehicle
from quad_common.errors import ConfigError
from quad_common.params import reference_steps
from traj_gen import make_trajectory

SPEC = SweepSpec(vehicle="hummingbird", rate_hz=50.0, controllers=("geometric",), speeds=(2.0, 6.0), duration=6.0)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "sweep.json"
    return run_speed_sweep(SPEC, out=out, log=lambda _text: None), out


def test_each_cell_is_the_flight_it_names(sweep):
    results, _ = sweep
    params = load_vehicle("hummingbird").to_quad_params()
    for speed in SPEC.speeds:
        trajectory = make_trajectory("circle", speed=speed)
        log = fly_closed_loop(
            make_controller("geometric", params, 0.02),
            trajectory,
            6.0,
            params,
            dt=0.02,
            horizon=reference_steps(0.02),
            initial_state=trajectory.start_state(drop=0.0),
        )
        cell = results["flights"]["circle"]["geometric"][f"{speed:g}"]
        assert cell["rmse_m"] == tracking_rmse(log) and cell["rmse_after_5s_m"] == tracking_rmse(log, after=5.0)
        assert not cell["lost"] and cell["tick_ms"]["p50"] > 0.0
        assert np.isfinite(cell["max_error_m"])


def test_the_json_and_the_table_are_written_beside_each_other(sweep):
    results, out = sweep
    assert json.loads(out.read_text())["spec"]["vehicle"] == "hummingbird"
    table = out.with_suffix(".md").read_text()
    assert table.strip() == format_sweep_table(results)
    assert "| circle | 2 m/s | 6 m/s |" in table and table.count("| geometric |") == 1
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # the RMSE-against-speed figure


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"controllers": ("nope",)}, "controllers"),
        ({"shapes": ("rd1",)}, "shapes"),
        ({"speeds": (0.0,)}, "speeds"),
        ({"duration": 5.0}, "duration"),
        ({"plant": "gazebo"}, "plant"),
        ({"vehicle": "nope"}, "vehicle"),
        ({"rate_hz": 400.0}, "rate_hz"),
        ({"drop": -1.0}, "drop"),
        ({"wind": "gusty"}, "wind"),
        ({"wind": "dryden"}, "wind"),  # RotorPy's wind on the builtin plant
        ({"plant": "rotorpy", "seeds": (1, 1)}, "seeds"),
        ({"plant": "rotorpy", "seeds": ()}, "seeds"),
    ],
)
def test_a_sweep_that_cannot_fly_is_refused_by_field(kwargs, field):
    with pytest.raises(ConfigError) as info:
        SweepSpec(**kwargs)
    assert info.value.field == field


def test_the_command_refuses_a_bad_sweep_with_exit_2():
    nnmpc = str(Path(sys.executable).parent / "nnmpc")
    out = subprocess.run(
        [nnmpc, "bench", "controllers", "--vehicle", "hummingbird", "--speeds", "-1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2 and "--speeds" in out.stderr


def test_the_oracle_of_a_rotorpy_sweep_flies_rotorpy_s_model(monkeypatch):
    from nnmpc_controller.analysis import speed_sweep
    from nnmpc_controller.control.rotorpy_model import RotorPyModel

    seen = []
    real = speed_sweep.make_controller

    def spy(name, params, dt, options):
        ctrl = real(name, params, dt, options)
        seen.append(type(ctrl.model))
        assert not ctrl.prepares  # linearised at the state, nothing prepared: the sweep reports no preparation
        raise StopIteration  # enough: the controller is built

    monkeypatch.setattr(speed_sweep, "make_controller", spy)
    with pytest.raises(StopIteration):
        speed_sweep._fly(SweepSpec(plant="rotorpy", controllers=("mpc-oracle",)), "mpc-oracle", "circle", 2.0)
    assert seen == [RotorPyModel]


def test_a_windy_cell_is_the_mean_of_its_seeds_flights():
    """Dryden gusts, two seeds: each seed's row is that seed's own flight (seeded gusts differ), the cell their
    mean, and a seed flown again gives the same flight."""
    spec = SweepSpec(
        vehicle="hummingbird",
        plant="rotorpy",
        controllers=("geometric",),
        speeds=(4.0,),
        duration=6.0,
        wind="dryden",
        seeds=(3, 4),
    )
    results = run_speed_sweep(spec, log=lambda _text: None, progress=False)
    cell = results["flights"]["circle"]["geometric"]["4"]
    rows = [cell["seeds"][s] for s in ("3", "4")]
    assert rows[0]["rmse_after_5s_m"] != rows[1]["rmse_after_5s_m"]
    assert cell["rmse_after_5s_m"] == pytest.approx(np.mean([r["rmse_after_5s_m"] for r in rows]), rel=1e-12)
    assert cell["tick_ms"]["n"] == sum(r["tick_ms"]["n"] for r in rows) == 2 * 600
    again = run_speed_sweep(SweepSpec(**{**spec.__dict__, "seeds": (4,)}), log=lambda _text: None, progress=False)[
        "flights"
    ]["circle"]["geometric"]["4"]
    assert again["rmse_after_5s_m"] == rows[1]["rmse_after_5s_m"]
    assert "Dryden" in format_sweep_table(results) or "dryden" in format_sweep_table(results)


def test_the_nnmpc_s_cells_give_its_tick_and_its_preparation_apart():
    """The Hummingbird's NNMPC runs the real-time iteration: the harness prepares each next tick after the
    command, as the node does. A cell's tick is the time from the state to the command; its preparation, and
    the two together, are reported beside it, for every tick, and the table gives both."""
    spec = SweepSpec(
        vehicle="hummingbird", rate_hz=50.0, controllers=("nnmpc", "geometric"), speeds=(2.0,), duration=6.0
    )
    results = run_speed_sweep(spec, log=lambda _text: None, progress=False)
    cells = results["flights"]["circle"]
    nnmpc, geometric = cells["nnmpc"]["2"], cells["geometric"]["2"]
    assert not nnmpc["lost"] and nnmpc["fallback_ticks"] == 0
    assert nnmpc["tick_ms"]["n"] == nnmpc["prepare_ms"]["n"] == nnmpc["tick_and_prepare_ms"]["n"] == 300
    assert nnmpc["tick_and_prepare_ms"]["max"] >= nnmpc["tick_ms"]["max"]
    assert nnmpc["tick_and_prepare_ms"]["p50"] > nnmpc["tick_ms"]["p50"] and nnmpc["prepare_ms"]["p50"] > 0.0
    assert "prepare_ms" not in geometric  # nothing to prepare
    t, both = nnmpc["tick_ms"], nnmpc["tick_and_prepare_ms"]
    row = next(line for line in format_sweep_table(results).splitlines() if line.startswith("| nnmpc |"))
    assert f"/ {t['p50']:.2f}, {t['p99']:.2f} ({both['p50']:.2f}, {both['p99']:.2f})" in row
