"""The execution layer (nnmpc_controller.execution): serial and on a real local Ray instance.

Checked: results come back in the jobs' order; a job that fails once is run again; one that fails twice is
reported by name, inputs and error while the others complete; a worker that dies is replaced and its job
rerun; every job runs with one thread per numerical library; in-process flights flown on 2 Ray workers are
bit for bit the serial ones (states, commands, metrics; the compute times aside); and the local Ray instance
listens on 127.0.0.1 only.
"""

from __future__ import annotations

import ipaddress
import os
from pathlib import Path

import numpy as np
import pytest

import execution_jobs as jobs_mod
from nnmpc_controller.analysis.experiments import PaperExperimentSpec, _disturbance, fly_flight
from nnmpc_controller.execution import SERIAL, Execution, Job, JobsFailed, check_graph_domains, run_jobs
from quad_common import QuadParams
from quad_common.errors import ConfigError

TESTS = Path(__file__).resolve().parents[1]


def _loopback(address: str) -> bool:
    ip = ipaddress.ip_address(address)
    mapped = getattr(ip, "ipv4_mapped", None)  # ::ffff:127.0.0.1, a v6 socket bound to the v4 loopback
    return ip.is_loopback or (mapped is not None and mapped.is_loopback)


def _mixed_jobs(tmp: Path) -> list[Job]:
    return [
        Job("square 3", jobs_mod.square, (3,)),
        Job("flaky", jobs_mod.fails_once, (str(tmp / "flaky"), 11)),
        Job("hopeless", jobs_mod.always_fails, (7,)),
        Job("square 4", jobs_mod.square, (4,), cost=5.0),
    ]


def _flight_jobs() -> list[Job]:
    spec = PaperExperimentSpec(quick=True, duration=7.0)
    disturbed = _disturbance(1.0, QuadParams(), seed=1001)
    return [
        Job("nnmpc rd1", fly_flight, ("nnmpc", "rd1", spec)),
        Job("geometric rd2, disturbed", fly_flight, ("geometric", "rd2", spec), {"sim_config": disturbed}),
        Job("mpc-oracle rd3", fly_flight, ("mpc-oracle", "rd3", spec), cost=2.0),
    ]


def _check_mixed_failure(exc: JobsFailed) -> None:
    assert [f.name for f in exc.failures] == ["hopeless"]
    failure = exc.failures[0]
    assert failure.attempts == 2 and failure.index == 2
    assert "ValueError: job 7 cannot succeed" in failure.error
    assert "execution_jobs.always_fails(7)" in failure.spec
    assert "1 of 4 jobs failed" in str(exc) and "hopeless" in str(exc)
    assert exc.results == [9, 11, None, 16]  # the others completed, in the jobs' order


def test_serial_jobs_keep_their_order_retry_once_and_report_what_failed(tmp_path: Path) -> None:
    with pytest.raises(JobsFailed) as info:
        run_jobs(_mixed_jobs(tmp_path), SERIAL, progress=False)
    _check_mixed_failure(info.value)
    assert run_jobs([Job(f"{i}", jobs_mod.square, (i,)) for i in range(5)], progress=False) == [0, 1, 4, 9, 16]
    assert run_jobs([], progress=False) == []


def test_a_serial_job_runs_with_one_thread_per_library() -> None:
    (seen,) = run_jobs([Job("threads", jobs_mod.thread_settings)], progress=False)
    assert seen["blas_threads"] in ([1], [])
    assert set(seen["env"].values()) == {"1"}


def test_ctrl_c_is_not_a_job_failure() -> None:
    def interrupted() -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_jobs([Job("ctrl-c", interrupted)], progress=False)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"workers": 0}, "--workers 0"), ({"workers": 2.5}, "--workers 2.5"), ({"address": " "}, "--ray-address")],
)
def test_bad_execution_settings_are_refused_by_name(kwargs: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        Execution(**kwargs)


def test_parallel_graph_flights_refuse_a_fixed_domain() -> None:
    with pytest.raises(ConfigError, match="ROS_DOMAIN_ID=5 is set, but flights that run at once need a domain each"):
        check_graph_domains(Execution(workers=2), {"ROS_DOMAIN_ID": "5"})
    check_graph_domains(Execution(workers=2), {})
    check_graph_domains(SERIAL, {"ROS_DOMAIN_ID": "5"})


@pytest.fixture(scope="module")
def ray_run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """One local 2-worker Ray run of everything the Ray tests check (Ray takes seconds to start)."""
    tmp = tmp_path_factory.mktemp("ray")
    before = set(jobs_mod.listening_sockets())
    mp = pytest.MonkeyPatch()
    mp.setenv("PYTHONPATH", os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))  # execution_jobs
    try:
        flights = _flight_jobs()
        extra = [
            Job("dies once", jobs_mod.dies_once, (str(tmp / "died"), 5)),
            Job("threads", jobs_mod.thread_settings),
            Job("sockets", jobs_mod.listening_sockets),
        ]
        with pytest.raises(JobsFailed) as info:
            run_jobs(_mixed_jobs(tmp) + flights + extra, Execution(workers=2), progress=False)
    finally:
        mp.undo()
    results = info.value.results
    return {"failure": info.value, "flights": results[4:7], "extra": results[7:], "before": before, "tmp": tmp}


@pytest.mark.timeout(300)
def test_ray_jobs_keep_their_order_retry_once_and_report_what_failed(ray_run: dict) -> None:
    exc = ray_run["failure"]
    _check_mixed_failure(JobsFailed(exc.failures, exc.results[:4]))
    assert (ray_run["tmp"] / "flaky").exists()


@pytest.mark.timeout(300)
def test_a_job_whose_worker_dies_is_run_again(ray_run: dict) -> None:
    assert ray_run["extra"][0] == 5
    assert (ray_run["tmp"] / "died").read_text() == "died"


@pytest.mark.timeout(300)
def test_ray_jobs_run_with_one_thread_per_library(ray_run: dict) -> None:
    seen = ray_run["extra"][1]
    assert seen["blas_threads"] in ([1], [])
    assert set(seen["env"].values()) == {"1"}


@pytest.mark.timeout(300)
def test_flights_on_two_ray_workers_equal_the_serial_ones(ray_run: dict) -> None:
    serial = run_jobs(_flight_jobs(), SERIAL, progress=False)
    for (row_s, flight_s), (row_r, flight_r) in zip(serial, ray_run["flights"], strict=True):
        np.testing.assert_array_equal(flight_r.states, flight_s.states)
        np.testing.assert_array_equal(flight_r.commands, flight_s.commands)
        np.testing.assert_array_equal(flight_r.t, flight_s.t)
        timing = {"compute_ms", "compute_total_s"}
        assert {k: v for k, v in row_r.items() if k not in timing} == {
            k: v for k, v in row_s.items() if k not in timing
        }
        assert row_s["ticks"] == 70 and not row_s["crashed"]


@pytest.mark.timeout(300)
def test_the_local_ray_instance_listens_on_loopback_only(ray_run: dict) -> None:
    during = set(ray_run["extra"][2])
    new = during - ray_run["before"]
    assert new, "the Ray instance opened no socket at all?"
    outside = sorted(s for s in new if not _loopback(s[1]))
    assert not outside, f"Ray listened beyond loopback: {outside}"


def test_the_local_instance_s_monitor_is_killed_before_the_shutdown_and_a_missing_handle_is_no_error() -> None:
    """Ray's monitor takes the whole 1 s of ray.shutdown's graceful wait: it is killed first, through Ray's node
    handle; a Ray without that handle, or one whose kill fails, still shuts down (by ray.shutdown alone)."""
    from types import SimpleNamespace

    from nnmpc_controller.execution import _stop_monitor

    def ray_with(node: object) -> SimpleNamespace:
        return SimpleNamespace(_private=SimpleNamespace(worker=SimpleNamespace(_global_node=node)))

    calls: list[dict] = []
    _stop_monitor(ray_with(SimpleNamespace(kill_monitor=lambda **kw: calls.append(kw))))
    assert calls == [{"check_alive": False}]

    def broken(**kw: object) -> None:
        raise RuntimeError("already gone")

    _stop_monitor(ray_with(SimpleNamespace(kill_monitor=broken)))
    _stop_monitor(ray_with(None))
    _stop_monitor(SimpleNamespace())
