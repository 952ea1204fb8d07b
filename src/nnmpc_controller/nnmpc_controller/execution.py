"""One execution layer for the heavy jobs: many independent flights, serially in process or as Ray tasks.

``nnmpc experiment``, ``nnmpc collect``, ``nnmpc bench controllers`` and the speed sweep describe their work
as a list of :class:`Job` (a module-level function and its inputs: spec, seed, model path) and hand it to
:func:`run_jobs` with an :class:`Execution`:

- ``workers=1`` and no address (the default): every job in this process, one after the other, as before;
- ``workers=N``: a local Ray instance with N CPUs, bound to 127.0.0.1 only, dashboard off, usage statistics
  off; each job a task of one CPU;
- ``address=ADDR``: the jobs join an existing Ray cluster (``ray start --head`` on one machine,
  ``ray start --address=HEAD:6379`` on the others).

The results come back in the order of the jobs, whatever order they finish in, and nothing in a job may
depend on where it ran: each carries its own seed, and every job runs with one BLAS/OpenMP/torch thread
(workers on N cores do not oversubscribe them, and the arithmetic is the same in every worker). A job that
raises, or whose worker dies, is run once more; if it fails again the others still complete, and
:class:`JobsFailed` names each failed job with its inputs and its error. One progress bar covers all
workers, with an ETA. Ctrl-C cancels what is left and shuts the local Ray instance down.

Ray is imported only when asked for. rclpy-free.
"""

from __future__ import annotations

import logging
import math
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

from nnmpc_controller.tools.progress import Progress
from quad_common.errors import ConfigError, NnmpcError

__all__ = [
    "SERIAL",
    "Execution",
    "Job",
    "JobFailure",
    "JobsFailed",
    "RunStats",
    "check_graph_domains",
    "run_jobs",
    "run_trials",
    "thread_env",
]

T = TypeVar("T")

RETRIES = 1  # a job that fails is run once more before it is reported
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")
LOOPBACK = "127.0.0.1"
_TUNE_ENV = {"TUNE_DISABLE_SIGINT_HANDLER": "1", "RAY_AIR_NEW_OUTPUT": "0"}


def thread_env() -> dict[str, str]:
    """The environment every job runs under: one thread for each numerical library."""
    return {name: "1" for name in THREAD_VARIABLES}


@dataclass(frozen=True)
class Job(Generic[T]):
    """One unit of work: ``fn(*args, **kwargs)``. ``fn`` is a module-level function (Ray ships it by name);
    ``name`` labels the job in the progress bar and in a failure report; ``cost`` is its expected relative
    run time: the costliest jobs start first, so a long one does not start last and run alone."""

    name: str
    fn: Callable[..., T]
    args: tuple[Any, ...] = ()
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    cost: float = 1.0

    def describe(self, limit: int = 400) -> str:
        """The job's inputs, as a failure report gives them."""
        parts = [repr(a) for a in self.args] + [f"{k}={v!r}" for k, v in self.kwargs.items()]
        text = f"{self.fn.__module__}.{self.fn.__qualname__}({', '.join(parts)})"
        return text if len(text) <= limit else text[: limit - 3] + "..."


@dataclass(frozen=True)
class JobFailure:
    """A job that failed on every attempt: its name, inputs and last error (with the end of its traceback)."""

    index: int
    name: str
    spec: str
    error: str
    attempts: int

    def __str__(self) -> str:
        return f"{self.name}: failed {self.attempts} times; last error: {self.error}\n    job: {self.spec}"


class JobsFailed(NnmpcError, RuntimeError):
    """Some jobs failed after their retry. ``results`` holds every job's result, None for the failed ones."""

    def __init__(self, failures: Sequence[JobFailure], results: Sequence[Any]) -> None:
        self.failures = list(failures)
        self.results = list(results)
        lines = [f"{len(self.failures)} of {len(self.results)} jobs failed (each retried {RETRIES} time):"]
        lines += [f"  {f}" for f in self.failures]
        super().__init__("\n".join(lines))


@dataclass(frozen=True)
class Execution:
    """Where jobs run: ``workers`` (1: serially, in process) or a Ray cluster at ``address``."""

    workers: int = 1
    address: str | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.workers, int) and 1 <= self.workers <= 1024):
            raise ConfigError(f"--workers {self.workers}: need an integer in [1, 1024]", field="workers")
        if self.address is not None and not self.address.strip():
            raise ConfigError("--ray-address: empty", field="ray_address")

    @property
    def serial(self) -> bool:
        return self.workers == 1 and self.address is None

    def describe(self) -> dict[str, Any]:
        """What results files record about where they ran (not part of the results proper)."""
        if self.serial:
            return {"engine": "serial", "workers": 1}
        if self.address is not None:
            return {"engine": "ray", "address": self.address}
        return {"engine": "ray", "workers": self.workers}


SERIAL = Execution()


def check_graph_domains(execution: Execution, env: Mapping[str, str] = os.environ) -> None:
    """Jobs that fly through the ROS 2 graph, several at once, need a DDS domain each: refuse a fixed
    ``ROS_DOMAIN_ID`` (each flight's launcher otherwise claims a free one, quad_common.domains)."""
    if not execution.serial and env.get("ROS_DOMAIN_ID", "").strip():
        raise ConfigError(
            f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} is set, but flights that run at once need a domain each: "
            "unset it (each flight then claims a free domain, see NNMPC_DOMAIN_POOL) or use --workers 1",
            field="workers",
        )


def _run_one(fn: Callable[..., T], args: tuple[Any, ...], kwargs: Mapping[str, Any]) -> tuple[T, float]:
    """A job under one thread per numerical library (in process and in every Ray worker); its result and
    how long it ran [s]."""
    from threadpoolctl import threadpool_limits

    t0 = time.perf_counter()
    before = _set_thread_env()  # also for the processes a job starts (a graph flight's nodes)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)
    try:
        with threadpool_limits(limits=1):
            result = fn(*args, **kwargs)
    finally:
        _restore_env(before)
    return result, time.perf_counter() - t0


def _set_thread_env() -> dict[str, str | None]:
    """:func:`thread_env` into ``os.environ``; what the variables were before."""
    before = {name: os.environ.get(name) for name in THREAD_VARIABLES}
    os.environ.update(thread_env())
    return before


def _restore_env(before: Mapping[str, str | None]) -> None:
    for name, value in before.items():  # the caller's environment as it was
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value


def _error_text(exc: BaseException) -> str:
    tail = "".join(traceback.format_exception(exc)[-3:]).strip().replace("\n", " | ")
    return f"{type(exc).__name__}: {exc}" if len(tail) > 600 else tail


@dataclass
class RunStats:
    """How a run of jobs went: its wall time, the time to start Ray, and each job's own run time."""

    wall_s: float = 0.0
    start_s: float = 0.0
    job_s: list[float | None] = field(default_factory=list)
    workers: int = 1  # the CPUs the jobs ran on (a cluster's, with --ray-address)

    def describe(self) -> dict[str, Any]:
        """For results files: the times, and the share of the workers' time spent running jobs."""
        busy = sum(t for t in self.job_s if t is not None)
        return {
            "wall_s": self.wall_s,
            "engine_start_s": self.start_s,
            "jobs_s": busy,
            "longest_job_s": max((t for t in self.job_s if t is not None), default=0.0),
            "cpus": self.workers,
            "utilisation": busy / (self.workers * self.wall_s) if self.wall_s > 0 else 0.0,
        }


def run_jobs(
    jobs: Sequence[Job[T]],
    execution: Execution = SERIAL,
    *,
    progress: bool = True,
    title: str = "",
    stats: RunStats | None = None,
) -> list[T]:
    """Run every job; their results in the order of ``jobs``. Raises :class:`JobsFailed` after the rest
    completed when any job failed twice; KeyboardInterrupt stops everything at once. ``stats``, when given,
    is filled with the run's times."""
    stats = stats if stats is not None else RunStats()
    if not jobs:
        return []
    t0 = time.monotonic()
    with Progress(len(jobs), enabled=progress) as bar:
        if execution.serial:
            results, failures = _run_serial(jobs, bar, title, stats)
        else:
            with _ray_session(execution) as ray:
                stats.start_s = time.monotonic() - t0
                stats.workers = int(ray.cluster_resources().get("CPU", execution.workers))
                results, failures = _run_ray(ray, jobs, bar, title, stats)
        bar.update(len(jobs), f"{title}{len(jobs) - len(failures)}/{len(jobs)} done")
    stats.wall_s = time.monotonic() - t0
    if failures:
        raise JobsFailed(sorted(failures, key=lambda f: f.index), results)
    return results  # type: ignore[return-value]  # no None left once nothing failed


def run_trials(
    jobs: Sequence[Job[dict[str, Any]]],
    execution: Execution = SERIAL,
    *,
    storage: Path,
    name: str = "sweep",
    cpus_per_trial: int = 1,
    progress: bool = True,
    title: str = "",
    stats: RunStats | None = None,
) -> list[dict[str, Any]]:
    """:func:`run_jobs` for jobs that are trials of a search (each returns a dict of its metrics): serially in
    process, or as the trials of one Ray Tune run (``storage / name``: Tune's experiment folder, each trial's
    reported metrics and TensorBoard events), ``cpus_per_trial`` CPUs each. The results come back in the order
    of ``jobs``; a trial that raises, or whose worker dies, is run once more (Tune's ``max_failures``); the
    failures of the rest are :class:`JobsFailed`, as for :func:`run_jobs`."""
    stats = stats if stats is not None else RunStats()
    if execution.serial or not jobs:
        return run_jobs(jobs, SERIAL, progress=progress, title=title, stats=stats)
    # Ctrl-C: KeyboardInterrupt out of Tuner.fit, as for every other run (Tune's own handler would wind the
    # run down and return); the output: this module's progress bar, not Tune's tables. Read as the run starts.
    before = {name: os.environ.get(name) for name in _TUNE_ENV}
    os.environ.update(_TUNE_ENV)
    t0 = time.monotonic()
    try:
        with Progress(len(jobs), enabled=progress) as bar, _ray_session(execution) as ray:
            stats.start_s = time.monotonic() - t0
            stats.workers = int(ray.cluster_resources().get("CPU", execution.workers))
            grid = _fit_trials(jobs, storage, name, cpus_per_trial, _trial_bar(bar, jobs, title))
            bar.update(len(jobs), f"{title}{sum(t.error is None for t in grid)}/{len(jobs)} done")
    finally:
        _restore_env(before)
    results: list[dict[str, Any] | None] = [None] * len(jobs)
    stats.job_s = [None] * len(jobs)
    failures = []
    for trial in grid:
        i = int(trial.config["job"])
        if trial.error is not None or "job_result" not in trial.metrics:
            error = _error_text(trial.error) if trial.error is not None else "the trial reported no result"
            failures.append(JobFailure(i, jobs[i].name, jobs[i].describe(), error, RETRIES + 1))
            continue
        results[i], stats.job_s[i] = trial.metrics["job_result"], float(trial.metrics["job_seconds"])
    stats.wall_s = time.monotonic() - t0
    if failures:
        raise JobsFailed(sorted(failures, key=lambda f: f.index), results)
    return results  # type: ignore[return-value]  # no None left once nothing failed


def _fit_trials(jobs: Sequence[Job[dict[str, Any]]], storage: Path, name: str, cpus: int, bar: Any) -> Any:
    """One Tune run over the jobs (a grid over their indices, costliest first); its ResultGrid."""
    from ray import tune

    order = sorted(range(len(jobs)), key=lambda i: (-jobs[i].cost, i))
    trainable = tune.with_resources(tune.with_parameters(_tune_trial, jobs=list(jobs)), {"cpu": cpus})
    tuner = tune.Tuner(
        trainable,
        param_space={"job": tune.grid_search(order)},
        tune_config=tune.TuneConfig(
            reuse_actors=True,  # the trials reuse the worker processes: no new process (and its imports) per trial
            trial_name_creator=lambda t: f"job_{int(t.config['job']):03d}",
            trial_dirname_creator=lambda t: f"job_{int(t.config['job']):03d}",
        ),
        run_config=tune.RunConfig(
            name=name,
            storage_path=str(storage.resolve()),
            verbose=0,
            failure_config=tune.FailureConfig(max_failures=RETRIES),
            callbacks=[bar],
        ),
    )
    return tuner.fit()


def _tune_trial(config: Mapping[str, Any], jobs: Sequence[Job[dict[str, Any]]]) -> None:
    """A Tune trial: job ``config["job"]`` under one thread per library; its result reported whole, and its
    numbers each on their own (Tune's tables and TensorBoard show those)."""
    from ray import tune

    job = jobs[int(config["job"])]
    result, seconds = _run_one(job.fn, job.args, job.kwargs)
    numbers = {k: v for k, v in result.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
    tune.report({**numbers, "job_result": result, "job_seconds": seconds})


def _trial_bar(bar: Progress, jobs: Sequence[Job[Any]], title: str) -> Any:
    """A Tune callback (run in the driver) that moves this module's progress bar as each trial ends."""
    from ray import tune

    class TrialBar(tune.Callback):
        done = 0

        def on_trial_complete(self, iteration: int, trials: Any, trial: Any, **info: Any) -> None:
            self._step(trial, "")

        def on_trial_error(self, iteration: int, trials: Any, trial: Any, **info: Any) -> None:
            self._step(trial, " FAILED")

        def _step(self, trial: Any, note: str) -> None:
            self.done += 1
            job = jobs[int(trial.config["job"])]
            bar.update(self.done, f"{title}{job.name}{note} ({len(jobs) - self.done} left)")

    return TrialBar()


def _run_serial(
    jobs: Sequence[Job[T]], bar: Progress, title: str, stats: RunStats
) -> tuple[list[T | None], list[JobFailure]]:
    results: list[T | None] = []
    failures = []
    stats.job_s = [None] * len(jobs)
    for i, job in enumerate(jobs):
        bar.update(i, f"{title}{job.name}")
        for attempt in range(1, RETRIES + 2):
            try:
                result, stats.job_s[i] = _run_one(job.fn, job.args, job.kwargs)
                results.append(result)
                break
            except Exception as exc:  # any failure of a job is reported, not fatal to the rest
                if attempt == RETRIES + 1:
                    failures.append(JobFailure(i, job.name, job.describe(), _error_text(exc), attempt))
                    results.append(None)
    return results, failures


@contextmanager
def _ray_session(execution: Execution) -> Iterator[Any]:
    """ray, initialised for ``execution`` (a local instance on loopback, or the cluster), shut down after."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no report to anyone
    local = execution.address is None
    if local:
        # Ray's own switch for a single-machine instance: every Ray server then binds 127.0.0.1 (without it
        # the GCS, raylet and workers listen on all interfaces). Read when ray is imported.
        os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    import ray

    if ray.is_initialized():
        raise ConfigError("a Ray instance is already running in this process", field="workers")
    before = _set_thread_env() if local else {}
    try:
        _init_ray(ray, execution)
        yield ray
    finally:
        if ray.is_initialized():
            if local:
                _stop_monitor(ray)
            ray.shutdown()
        _restore_env(before)


def _stop_monitor(ray: Any) -> None:
    """Kill the local instance's autoscaler monitor (a fixed-size local instance has nothing to scale) before
    ``ray.shutdown``, which would send it SIGTERM and wait: it takes the whole second Ray grants before its
    SIGKILL, 1.0 of the 1.1 s shutdown measured on the 2-core machine, on every run. Through Ray's own node
    handle (``kill_monitor``, not public API: pinned Ray); if that is not there, ``ray.shutdown`` does it all."""
    node = getattr(getattr(getattr(ray, "_private", None), "worker", None), "_global_node", None)
    kill_monitor = getattr(node, "kill_monitor", None)
    if kill_monitor is None:
        return
    try:
        kill_monitor(check_alive=False)
    except Exception:  # a failure here only costs the wait it was meant to save
        pass


def _init_ray(ray: Any, execution: Execution) -> None:
    """``ray.init`` for ``execution``. A local instance's workers inherit the thread variables from this
    process (set by the caller), so it needs no runtime environment: with one, Ray could not give the first
    jobs the workers it prestarts and started new ones (0.4 s more a run on the 2-core machine). A cluster's
    workers are told them in the runtime environment."""
    if execution.address is None:
        ray.init(
            num_cpus=execution.workers,
            include_dashboard=False,
            _node_ip_address=LOOPBACK,
            log_to_driver=False,
            logging_level=logging.ERROR,
        )
        addresses = sorted({str(n.get("NodeManagerAddress")) for n in ray.nodes()})
        if addresses != [LOOPBACK]:
            ray.shutdown()
            raise ConfigError(
                f"the local Ray instance came up on {', '.join(addresses)}, not {LOOPBACK} only "
                "(was ray imported before this run?)",
                field="workers",
            )
    else:
        ray.init(
            address=execution.address,
            log_to_driver=False,
            logging_level=logging.ERROR,
            runtime_env={"env_vars": thread_env()},
        )


def _run_ray(
    ray: Any, jobs: Sequence[Job[T]], bar: Progress, title: str, stats: RunStats
) -> tuple[list[T | None], list[JobFailure]]:
    """Submit every job, costliest first; gather as they finish, into the jobs' order."""
    task = ray.remote(num_cpus=1, max_retries=RETRIES, retry_exceptions=True)(_run_one)
    order = sorted(range(len(jobs)), key=lambda i: (-jobs[i].cost, i))
    pending = {task.remote(jobs[i].fn, jobs[i].args, dict(jobs[i].kwargs)): i for i in order}
    results: list[T | None] = [None] * len(jobs)
    stats.job_s = [None] * len(jobs)
    failures: list[JobFailure] = []
    done = 0
    t0 = time.monotonic()
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            for ref in ready:
                i = pending.pop(ref)
                try:
                    results[i], stats.job_s[i] = ray.get(ref)
                except Exception as exc:  # a task's error or a dead worker: reported by name
                    cause = getattr(exc, "cause", None) or exc
                    failures.append(JobFailure(i, jobs[i].name, jobs[i].describe(), _error_text(cause), RETRIES + 1))
                done += 1
                bar.update(done, f"{title}{jobs[i].name} ({len(pending)} left)")
            if not ready:
                bar.update(done, f"{title}{len(pending)} left, {_rate(done, t0)}")
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    return results, failures


def _rate(done: int, t0: float) -> str:
    elapsed = time.monotonic() - t0
    return f"{done / elapsed * 60:.1f} jobs/min" if done and elapsed > 0 and math.isfinite(elapsed) else "starting"
