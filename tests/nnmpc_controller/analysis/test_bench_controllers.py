"""``nnmpc bench controllers`` on a small set: the table, the JSON and the targets are consistent (no timing asserted)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from nnmpc_controller.analysis.bench_controllers import ControllerBenchSpec


@pytest.mark.slow
def test_controller_bench_writes_consistent_json(tmp_path):
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [
            str(Path(sys.executable).parent / "nnmpc"),
            "bench",
            "controllers",
            "--controllers",
            "nnmpc,mpc-oracle,geometric",
            "--trajectories",
            "rd1",
            "--quick",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = json.loads(out.read_text())
    assert set(results["timing_ms"]) == {"nnmpc", "mpc-oracle", "geometric"}
    for row in results["timing_ms"].values():
        assert row["n"] == 60 and 0 < row["p50"] <= row["p99"] <= row["max"] and math.isfinite(row["p50_over_nnmpc"])
    assert results["timing_ms"]["nnmpc"]["p50_over_nnmpc"] == 1.0
    rd1 = results["tracking"]["rd1"]
    for row in rd1.values():
        assert math.isfinite(row["rmse_after_5s_m"]) and row["rmse_after_5s_m"] <= row["max_error_m"]
    assert not rd1["nnmpc"]["crashed"] and rd1["nnmpc"]["fallback_ticks"] == 0
    targets = {t["target"]: t for t in results["targets"]}
    assert "nnmpc tick p99 <= 10 ms" in targets and "rd1: nnmpc within 25% of mpc-oracle" in targets
    assert targets["rd1: nnmpc within 25% of mpc-oracle"]["met"] == (
        rd1["nnmpc"]["rmse_after_5s_m"] <= 1.25 * rd1["mpc-oracle"]["rmse_after_5s_m"]
    )
    for name in ("nnmpc", "mpc-oracle", "geometric"):  # one table row each
        assert any(line.startswith(name) for line in proc.stdout.splitlines()), proc.stdout


@pytest.mark.parametrize(
    "kwargs,word",
    [
        ({"controllers": ("nope",)}, "unknown"),
        ({"controllers": ("geometric",)}, "nnmpc"),
        ({"duration": 3.0}, "duration"),
        ({"timing_ticks": 2}, "timing_ticks"),
    ],
)
def test_controller_bench_refuses_bad_specs(kwargs, word):
    with pytest.raises(ValueError, match=word):
        ControllerBenchSpec(**kwargs)


@pytest.mark.parametrize("what", ["parts", "controllers", "scale", "viz"])
@pytest.mark.parametrize("case", ["directory", "file_above"])
def test_bench_refuses_an_unwritable_out_before_measuring(tmp_path, capsys, what, case):
    """A directory as ``--out``, or a file where a folder above it would be, stops the command at once with exit
    2 and a message naming it, not with a traceback after minutes of measuring (seen: ``--out /tmp/b2`` after a
    5 min bench). Folders that do not exist yet are created by the benchmarks, so they are not refused."""
    from nnmpc_controller.tools.cli import main

    (tmp_path / "a_file").write_text("")
    out = tmp_path if case == "directory" else tmp_path / "a_file" / "new" / "bench.json"
    assert main(["bench", what, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"--out {out}" in err
    assert ("is a directory" if case == "directory" else f"{tmp_path / 'a_file'} is a file") in err
    assert not list(tmp_path.rglob("*.json"))


def test_an_out_in_folders_still_to_be_made_is_accepted(tmp_path):
    """The check lets through what the benchmarks' own ``mkdir(parents=True)`` handles (`--out out/bench.json`
    in a fresh checkout, the command's own example)."""
    from nnmpc_controller.tools.cli.bench import _check_writable

    _check_writable(tmp_path / "out" / "deeper" / "bench.json")
    _check_writable(Path("out/bench.json"))  # relative, in the current folder
