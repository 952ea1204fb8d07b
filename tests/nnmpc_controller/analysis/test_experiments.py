"""`nnmpc experiment paper --quick` end to end: the files it writes, and that they agree with each other.

One run of the real command (every controller, the shipped models, real
OSQP and IPOPT) serves every test here; the checks are exact where the
numbers must be identical (a flight without disturbance is the same flight
whatever its seed; a table cell is the JSON's number) and structural
elsewhere (every row present, every number finite, every figure a real
image).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nnmpc_controller.analysis.experiments import (
    CASE2_MODELS,
    MATRIX_CONTROLLERS,
    PAPER,
    README_BEGIN,
    README_END,
    ROBUSTNESS_CONTROLLERS,
    TRAJECTORIES,
    PaperExperimentSpec,
    format_markdown,
    update_readme,
)

pytestmark = pytest.mark.slow  # minutes of in-process flights; `make test-fast` leaves it out

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, str]:
    out = tmp_path_factory.mktemp("paper_quick")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        # On 2 workers (a local Ray instance): the suite's run of the command and of the execution layer under it
        # (that 2 workers give the serial results is test_execution's and test_parallel_flights').
        [
            str(Path(sys.executable).parent / "nnmpc"),
            "experiment",
            "paper",
            "--quick",
            "--out",
            str(out),
            "--workers",
            "2",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=1200,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "flights in" in proc.stderr and "done" in proc.stderr  # the progress bar and the summary go to stderr
    return out, json.loads((out / "results.json").read_text()), (out / "results.md").read_text()


def _numbers(obj, path=""):
    """Every number in a JSON tree, with its path."""
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return
    if isinstance(obj, (int, float)):
        yield path, obj
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield from _numbers(v, f"{path}.{k}")
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            yield from _numbers(v, f"{path}[{i}]")


@pytest.mark.timeout(1500)
def test_quick_mode_writes_every_result_and_figure(quick_run) -> None:
    out, res, _md = quick_run
    spec = PaperExperimentSpec(quick=True)
    assert res["spec"]["quick"] is True and res["spec"]["duration"] == spec.duration
    assert set(res) >= {
        "machine",
        "tracking",
        "case1",
        "case2",
        "case3",
        "table3",
        "robustness",
        "ablations",
        "agreement",
        "figures",
        "models",
    }
    # Every number is finite (None marks "never settled" / "no successful flight", and is allowed).
    bad = [(p, v) for p, v in _numbers(res) if not math.isfinite(v)]
    assert not bad, bad
    # The matrix is complete, and every flight's RMSE is a real error (not zero, not absurd).
    assert list(res["tracking"]) == list(TRAJECTORIES)
    for traj in TRAJECTORIES:
        assert list(res["tracking"][traj]) == list(MATRIX_CONTROLLERS)
        for name, row in res["tracking"][traj].items():
            assert row["ticks"] <= round(spec.duration / 0.1)
            assert row["crashed"] == (row["ticks"] < round(spec.duration / 0.1)), (traj, name)
            assert row["rmse_m"] > 0.0 and (row["crashed"] or row["rmse_m"] < 10.0)
    # The shipped NNMPC flies the circles: tracking within the issue-5 bounds even on a 12 s flight.
    for traj in ("rd1", "rd2"):
        assert not res["tracking"][traj]["nnmpc"]["crashed"]
        assert res["tracking"][traj]["nnmpc"]["rmse_after_5s_m"] < 0.2
    # Figures: non-empty PNGs with content (not a blank canvas).
    import matplotlib.image as mpimg

    assert len(res["figures"]) >= 10
    for fig in res["figures"]:
        path = out / fig
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", fig
        img = mpimg.imread(path)
        assert img.shape[0] > 200 and img.shape[1] > 200, fig
        assert float(np.std(img[..., :3])) > 0.02, f"{fig} is blank"
    for name in ("case1", "case2", "case3"):
        assert any(f.startswith(name + "/") for f in res["figures"]), name
    assert "robustness.png" in res["figures"] and "horizon.png" in res["figures"]


@pytest.mark.timeout(1500)
def test_quick_mode_results_agree_with_each_other(quick_run) -> None:
    _out, res, _md = quick_run
    spec = res["spec"]
    # Case 1 is the matrix's NNMPC on rd1; the LTV ablation row is the matrix's NNMPC.
    for key, value in res["case1"].items():
        assert res["tracking"]["rd1"]["nnmpc"][key] == value
    for traj in spec["ablation_trajectories"]:
        assert res["ablations"]["linearisation"]["ltv"][traj] == res["tracking"][traj]["nnmpc"]
    # Table 3: ratios are with / without, the paper's are its Table 3.
    for traj, row in res["table3"].items():
        assert row["with_linearisation_s"] == res["tracking"][traj]["nnmpc"]["compute_total_s"]
        assert row["without_linearisation_s"] == res["tracking"][traj]["nmpc-node"]["compute_total_s"]
        assert row["ratio"] == pytest.approx(row["with_linearisation_s"] / row["without_linearisation_s"], rel=1e-12)
        assert (row["paper_with_s"], row["paper_without_s"]) == tuple(PAPER["table3_s"][traj])
        # Total compute is the per-tick mean times the ticks.
        nn = res["tracking"][traj]["nnmpc"]
        assert nn["compute_total_s"] == pytest.approx(nn["compute_ms"]["mean"] * nn["ticks"] / 1e3, rel=1e-9)
    # Case 2 holds both sample lengths, trained on the same flights.
    assert set(res["case2"]) == {*CASE2_MODELS, "default"}
    assert [res["case2"][m]["window"] for m in CASE2_MODELS] == [51, 151]
    # Robustness: every controller at every level; shares are counts over flights.
    for traj in spec["robustness_trajectories"]:
        assert list(res["robustness"][traj]) == list(ROBUSTNESS_CONTROLLERS)
        for name, levels in res["robustness"][traj].items():
            assert [r["sigma"] for r in levels.values()] == spec["sigmas"]
            for r in levels.values():
                assert r["flights"] == spec["seeds"] == len(r["per_flight"])
                assert r["successes"] == sum(f["success"] for f in r["per_flight"])
                assert r["success_share"] == r["successes"] / r["flights"]
                for f in r["per_flight"]:
                    assert f["success"] == (not f["crashed"] and f["max_error_after_5s_m"] <= spec["success_bound_m"])
            # Without disturbance the seed changes nothing: each seed flies the matrix's flight exactly.
            calm = levels["0"]["per_flight"]
            matrix = res["tracking"][traj][name]
            for f in calm:
                if f["fallback_ticks"] == 0 and matrix["fallback_ticks"] == 0:  # a time-budget fallback depends on load
                    assert f["rmse_after_5s_m"] == matrix["rmse_after_5s_m"], (traj, name)
    geo_calm = res["robustness"]["rd1"]["geometric"]["0"]["per_flight"]
    assert all(f["rmse_after_5s_m"] == res["tracking"]["rd1"]["geometric"]["rmse_after_5s_m"] for f in geo_calm)
    # Disturbance changes the flight.
    disturbed = res["robustness"]["rd1"]["geometric"][f"{max(spec['sigmas']):g}"]["per_flight"]
    assert all(f["rmse_after_5s_m"] != geo_calm[0]["rmse_after_5s_m"] for f in disturbed)
    # Ablations: every variant on every ablation trajectory.
    abl = res["ablations"]
    assert set(abl["linearisation"]) == {"ltv", "current"}
    assert set(abl["structure"]) == {"graybox-l51", "blackbox-l51"}
    assert [int(n) for n in abl["horizon"]] == spec["horizons"]
    for group in abl.values():
        for by_traj in group.values():
            assert list(by_traj) == spec["ablation_trajectories"]


@pytest.mark.timeout(1500)
def test_quick_mode_markdown_has_every_row_from_the_json(quick_run) -> None:
    _out, res, md = quick_run
    assert md == format_markdown(res)
    lines = md.splitlines()

    def row(first_cell: str) -> str:
        hits = [ln for ln in lines if ln.startswith(f"| {first_cell} |")]
        assert len(hits) >= 1, f"no table row for {first_cell!r}"
        return hits[0]

    for name in MATRIX_CONTROLLERS:
        r = row(name)
        cell = res["tracking"]["rd1"][name]
        assert cell["crashed"] or f"{cell['rmse_after_5s_m']:.3f}" in r
    for traj, t3 in res["table3"].items():
        r = row(traj)
        assert (
            f"{t3['ratio']:.3f}" in r and f"{t3['paper_ratio']:.3f}" in r and f"{t3['with_linearisation_s']:.2f} s" in r
        )
    for model in (*CASE2_MODELS, "default"):
        row(model)
    for traj in res["robustness"]:
        head = row(f"{traj}: controller")
        for sigma in res["spec"]["sigmas"]:
            assert f"σ = {sigma:g} m/s²" in head
    for name in (
        "linearised along the shifted prediction (LTV, eq. 29; default)",
        "linearised about the current state only",
        "gray-box model, l = 51, 24 excitation flights",
        "black-box model, l = 51, the same flights",
        *(f"horizon N = {n} (both stages)" for n in res["spec"]["horizons"]),
    ):
        row(name)
    for claim in res["agreement"]:
        assert f"| {claim['claim']} | {'yes' if claim['agrees'] else '**no**'} |" in md
    for fig in res["figures"]:
        assert f"]({fig})" in md


@pytest.mark.timeout(1500)
def test_readme_block_is_regenerated_from_the_results(quick_run, tmp_path: Path) -> None:
    out, _res, _md = quick_run
    readme = tmp_path / "README.md"
    readme.write_text(f"# Title\n\nbefore\n{README_BEGIN}\nstale\n{README_END}\nafter\n")
    update_readme(readme, out)
    text = readme.read_text()
    assert text.startswith("# Title\n\nbefore\n") and text.endswith("after\n") and "stale" not in text
    block = text.split(README_BEGIN)[1].split(README_END)[0]
    assert "`nnmpc experiment paper --out DIR --quick`" in block
    for fig in ("case3_error_norms.png", "robustness.png", "horizon.png"):
        assert (tmp_path / "docs" / "results" / fig).stat().st_size > 10_000
        assert f"](docs/results/{fig})" in block
    # Without the markers, it refuses and names them.
    bare = tmp_path / "bare.md"
    bare.write_text("# nothing to replace\n")
    with pytest.raises(ValueError, match="generated block"):
        update_readme(bare, out)


def test_the_repository_readme_is_generated_by_a_full_run() -> None:
    text = (REPO / "README.md").read_text()
    assert text.count(README_BEGIN) == 1 and text.count(README_END) == 1
    block = text.split(README_BEGIN)[1].split(README_END)[0]
    assert "Generated by `nnmpc experiment paper --out DIR` on" in block, (
        "the README's Results must come from a full run"
    )
    for fig in ("case3_error_norms.png", "robustness.png", "horizon.png"):
        assert (REPO / "docs" / "results" / fig).is_file()


def test_bad_experiment_settings_are_refused_by_name(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="duration"):
        PaperExperimentSpec(duration=3.0)
    with pytest.raises(ValueError, match="sigmas"):
        PaperExperimentSpec(sigmas=(float("nan"),))
    with pytest.raises(ValueError, match="horizons"):
        PaperExperimentSpec(horizons=(2,))
    with pytest.raises(ValueError, match="seeds"):
        PaperExperimentSpec(seeds=-1)
    nnmpc = str(Path(sys.executable).parent / "nnmpc")
    out = tmp_path / "never"
    proc = subprocess.run(
        [nnmpc, "experiment", "paper", "--out", str(out), "--retrain", "--data", "/nonexistent/flights", "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1 and "/nonexistent/flights" in proc.stderr and "FAILED" in proc.stderr
    assert not (out / "results.json").exists()


def test_the_full_run_is_planned_flight_by_flight_each_flown_once() -> None:
    """The plan of the full run (no flight flown): the paper's flights in the experiments' order, a flight asked
    for twice (Case 2's graybox-l51 on R_d2, the structure ablation's too) planned once, labels unique."""
    from nnmpc_controller.analysis import experiments as ex
    from quad_common import QuadParams

    spec = PaperExperimentSpec()
    planner = ex._Planner()
    models = {n: f"/models/{n}" for n in (*CASE2_MODELS, "blackbox-l51")}
    ex._experiments(planner, spec, QuadParams(), models, ex._header(spec))
    labels = [r.label for r in planner.requests]
    assert len(labels) == len(set(labels))
    robustness = len(ROBUSTNESS_CONTROLLERS) * len(spec.robustness_trajectories) * len(spec.sigmas) * spec.seeds
    ablations = len(spec.ablation_trajectories) * (1 + 2 + len(spec.horizons))
    asked = len(MATRIX_CONTROLLERS) * len(TRAJECTORIES) + len(CASE2_MODELS) + robustness + ablations
    assert len(labels) == asked - 1 == 283
    assert labels[: len(MATRIX_CONTROLLERS)] == [f"{c} on rd1" for c in MATRIX_CONTROLLERS]
    twice = [r for r in planner.requests if r.label == "nnmpc (graybox-l51) on rd2"]
    assert len(twice) == 1 and twice[0].kwargs == {"model": "/models/graybox-l51"}
    with pytest.raises(ValueError, match="two different flights of the run are labelled 'x'"):
        planner("x", "nnmpc", "rd1")
        planner("x", "geometric", "rd1")


def test_the_longest_flight_is_started_first() -> None:
    """The jobs' costs, by which parallel runs start them (execution sorts by (-cost, plan order)): in --quick,
    nmpc-node on R_d3 is about half the run (IPOPT meets its per-tick CPU budget on R_d3's peaks); tied with
    nmpc-node on R_d1 and R_d2, it started third and ran alone at the end of a 2-worker run."""
    from nnmpc_controller.analysis import experiments as ex
    from nnmpc_controller.analysis.metrics import flight_cost
    from quad_common import QuadParams

    spec = PaperExperimentSpec(quick=True)
    planner = ex._Planner()
    models = {n: f"/models/{n}" for n in (*CASE2_MODELS, "blackbox-l51")}
    ex._experiments(planner, spec, QuadParams(), models, ex._header(spec))
    costs = {r.label: ex._cost(r) for r in planner.requests}
    first = sorted(costs, key=lambda label: -costs[label])
    assert first[:3] == ["nmpc-node on rd3", "nmpc-node on rd1", "nmpc-node on rd2"]
    assert costs["nmpc-node on rd3"] > costs["nmpc-node on rd1"] + costs["nmpc-node on rd2"]
    assert flight_cost("nmpc-nominal", "rd3") > flight_cost("nmpc-nominal", "rd1") > flight_cost("nnmpc", "rd3")
    assert flight_cost("someone-else", "rd3") == 1.0  # a controller without a figure: the NNMPC's
