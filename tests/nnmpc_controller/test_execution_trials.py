"""``execution.run_trials``: the jobs of a search as Ray Tune trials on a real local Ray instance, or serially.

Checked: each trial's whole result (numbers, nested values) comes back in the jobs' order, equal to the serial
run's; a trial that fails once is run again, one whose worker dies too; one that fails twice is reported by name
while the rest complete; trials run with one thread per library; Tune's experiment folder holds each trial's
reported figures; the local Ray instance listens on 127.0.0.1 only while Tune runs.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

import execution_jobs as jobs_mod
from nnmpc_controller.execution import SERIAL, Execution, Job, JobsFailed, RunStats, run_trials

TESTS = Path(__file__).resolve().parents[1]


def _trial_jobs(tmp: Path) -> list[Job]:
    m = jobs_mod.as_metrics
    return [
        Job("square 3", m, ("square", 3)),
        Job("flaky", m, ("fails_once", str(tmp / "flaky"), 11)),
        Job("hopeless", m, ("always_fails", 7)),
        Job("dies once", m, ("dies_once", str(tmp / "died"), 5), cost=3.0),
        Job("threads", m, ("thread_settings",)),
        Job("sockets", m, ("listening_sockets",)),
    ]


def _run(tmp: Path, execution: Execution) -> tuple[JobsFailed, RunStats]:
    stats = RunStats()
    with pytest.raises(JobsFailed) as info:
        run_trials(_trial_jobs(tmp), execution, storage=tmp, name="t", progress=False, stats=stats)
    return info.value, stats


@pytest.fixture(scope="module")
def tune_run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """One 2-worker Tune run of every trial job, and the same serially (ray starts in seconds)."""
    serial_tmp, ray_tmp = tmp_path_factory.mktemp("serial"), tmp_path_factory.mktemp("tune")
    before = set(jobs_mod.listening_sockets())
    mp = pytest.MonkeyPatch()
    mp.setenv("PYTHONPATH", os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))  # execution_jobs
    try:
        ray_failure, ray_stats = _run(ray_tmp, Execution(workers=2))
    finally:
        mp.undo()
    # the serial run must not die with its job: that one is Ray's to survive
    serial_jobs = [j for j in _trial_jobs(serial_tmp) if j.name != "dies once"]
    with pytest.raises(JobsFailed) as info:
        run_trials(serial_jobs, SERIAL, storage=serial_tmp, progress=False)
    return {"ray": ray_failure, "stats": ray_stats, "serial": info.value, "tmp": ray_tmp, "before": before}


@pytest.mark.timeout(300)
def test_trials_come_back_whole_in_order_and_equal_the_serial_ones(tune_run: dict) -> None:
    ray, serial = tune_run["ray"].results, tune_run["serial"].results
    assert ray[0] == serial[0] == {"value": 9, "half": 4.5, "nested": {"args": [3]}}
    assert ray[1]["value"] == serial[1]["value"] == 11  # failed once, run again
    assert ray[2] is None and serial[2] is None
    assert ray[3]["value"] == 5 and (tune_run["tmp"] / "died").read_text() == "died"  # its worker died once
    assert tune_run["stats"].workers == 2 and all(
        t is not None for i, t in enumerate(tune_run["stats"].job_s) if i != 2
    )


@pytest.mark.timeout(300)
def test_a_trial_that_fails_twice_is_reported_by_name_and_the_rest_complete(tune_run: dict) -> None:
    for failure in (tune_run["ray"], tune_run["serial"]):
        assert [f.name for f in failure.failures] == ["hopeless"]
        assert failure.failures[0].attempts == 2 and failure.failures[0].index == 2
        assert "job 7 cannot succeed" in failure.failures[0].error
        assert "execution_jobs.as_metrics('always_fails', 7)" in failure.failures[0].spec


@pytest.mark.timeout(300)
def test_trials_run_with_one_thread_per_library(tune_run: dict) -> None:
    seen = tune_run["ray"].results[4]["value"]
    assert seen["blas_threads"] in ([1], [])
    assert set(seen["env"].values()) == {"1"}


@pytest.mark.timeout(300)
def test_tune_s_experiment_folder_holds_each_trial_s_figures(tune_run: dict) -> None:
    folder = tune_run["tmp"] / "t"
    square = json.loads((folder / "job_000" / "result.json").read_text().splitlines()[-1])
    assert square["value"] == 9 and square["half"] == 4.5  # the numbers, for Tune's tables and TensorBoard
    assert square["job_result"] == {"value": 9, "half": 4.5, "nested": {"args": [3]}}
    assert sorted(p.name for p in folder.glob("job_*")) == [f"job_{i:03d}" for i in range(6)]


@pytest.mark.timeout(300)
def test_the_local_ray_instance_under_tune_listens_on_loopback_only(tune_run: dict) -> None:
    from test_execution import _loopback

    during = set(tune_run["ray"].results[5]["value"])
    new = {tuple(s) for s in during} - tune_run["before"]
    assert new, "the Ray instance opened no socket at all?"
    outside = sorted(s for s in new if not _loopback(s[1]))
    assert not outside, f"Ray listened beyond loopback: {outside}"


def test_no_trial_is_no_run(tmp_path: Path) -> None:
    assert run_trials([], Execution(workers=2), storage=tmp_path, progress=False) == []
