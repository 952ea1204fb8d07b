"""``nnmpc bench scale``: the execution layer's speed-up, one worker against N, measured back to back.

Each pair runs the same work serially and then on a local Ray instance of N workers
(:mod:`nnmpc_controller.execution`), and reports both wall times, their ratio, Ray's start-up time and the
workers' utilisation, and whether the results were the same:

- ``experiment``: ``nnmpc experiment paper --quick`` (43 in-process flights);
- ``collect``: ``nnmpc collect --flights 8`` (60 s lockstep flights through the ROS 2 graph, each on a DDS
  domain of its own, the nodes of each composed in one process), the same with ``--separate-processes``
  (a process per node), and ``--flights 24`` (the default: Ray's start and stop spread over more flights);
  left out when ``ROS_DOMAIN_ID`` is set, since flights at once need a domain each.

``quick`` (the CI-sized run) replaces both by six 7 s in-process flights. No rclpy here.

Before each pair, the machine's own ceiling at that moment (:func:`machine_ceiling`): N copies of a CPU-bound
Python loop at once against one alone, no Ray and no DDS. On a shared virtual machine N vCPUs need not do N
times the work of one (the project's 2-core machine gave 1.1-2.2x within one hour), and no run on Ray can
scale past what the machine gives.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from nnmpc_controller.analysis.experiments import PaperExperimentSpec, fly_flight, run_paper_experiments
from nnmpc_controller.analysis.metrics import machine_description
from nnmpc_controller.execution import SERIAL, Execution, Job, RunStats, run_jobs

__all__ = ["TIMING_KEYS", "machine_ceiling", "run_scale_bench", "same_results"]

# What a results file holds that is measured, not computed: left out when two runs are compared.
TIMING_KEYS = frozenset({"compute_ms", "compute_total_s", "wall_s", "table3", "execution", "date", "machine"})
COLLECT_FLIGHTS = 8
CEILING_LOOP = 8_000_000  # iterations of the ceiling's loop: about 0.5 s alone on the project's 2-core machine


def same_results(a: Any, b: Any, path: str = "") -> list[str]:
    """Where two results trees differ (paths), the measured keys (:data:`TIMING_KEYS`) aside, and so any entry
    that says it is decided by measured times (``"measured": True`` in both, as the agreement with the
    paper's Table 3 on the compute time)."""
    if isinstance(a, dict) and isinstance(b, dict):
        if a.get("measured") is True and b.get("measured") is True:
            return []
        keys = (set(a) | set(b)) - TIMING_KEYS
        return [p for k in sorted(keys) for p in same_results(a.get(k), b.get(k), f"{path}/{k}")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [p for i, (x, y) in enumerate(zip(a, b, strict=True)) for p in same_results(x, y, f"{path}[{i}]")]
    both_nan = isinstance(a, float) and isinstance(b, float) and a != a and b != b
    return [] if a == b or both_nan else [path or "/"]


_CPU_LOOP = "s = 0\nfor i in range({n}):\n    s += i"  # pure Python: one core, no memory traffic to speak of


def machine_ceiling(workers: int, *, repeats: int = 5, loop: int = 8_000_000) -> dict[str, Any]:
    """How much more work ``workers`` CPU-bound processes do at once than one alone, on this machine now.

    Each repeat times one process running a fixed Python loop (about 0.5 s on the project's 2-core machine),
    then ``workers`` processes running it at once (the wall time until the last ends): the ceiling of that
    repeat is ``workers`` x alone / together, ``workers`` on cores of one's own. Returns the medians over the
    repeats and each repeat's ceiling.
    """

    def wall(n: int) -> float:
        t0 = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", _CPU_LOOP.format(n=loop)]) for _ in range(n)]
        for proc in procs:
            if proc.wait() != 0:
                raise RuntimeError(f"the ceiling's CPU loop exited with status {proc.returncode}")
        return time.perf_counter() - t0

    alone, together = [], []
    for _ in range(repeats):
        alone.append(wall(1))
        together.append(wall(workers))
    ceilings = [workers * a / t for a, t in zip(alone, together, strict=True)]
    return {
        "alone_s": statistics.median(alone),
        "together_s": statistics.median(together),
        "ceiling": statistics.median(ceilings),
        "ceilings": ceilings,
        "repeats": {"alone_s": alone, "together_s": together},
    }


def _quick_pair(execution: Execution) -> dict[str, Any]:
    spec = PaperExperimentSpec(quick=True, duration=7.0)
    jobs = [
        Job(f"{c} on {t}", fly_flight, (c, t, spec))
        for c in ("nnmpc", "mpc-oracle", "geometric")
        for t in ("rd1", "rd3")
    ]
    stats = RunStats()
    rows = run_jobs(jobs, execution, progress=False, stats=stats)
    return {"results": [row for row, _ in rows], **stats.describe()}


def _experiment_pair(execution: Execution, folder: Path) -> dict[str, Any]:
    t0 = time.monotonic()
    results = run_paper_experiments(
        PaperExperimentSpec(quick=True), folder, progress=False, log=lambda _: None, execution=execution
    )
    return {"results": results, **results["execution"], "wall_s": time.monotonic() - t0}


def _collect_pair(flights: int, compose: bool) -> Callable[[Execution, Path], dict[str, Any]]:
    def run(execution: Execution, folder: Path) -> dict[str, Any]:
        from nnmpc_controller.learning.collect import CollectSpec, collect

        t0, stats = time.monotonic(), RunStats()
        spec = CollectSpec(out=folder, flights=flights, compose=compose)
        summaries = collect(spec, progress=False, execution=execution, stats=stats)
        for summary in summaries:
            summary.pop("bag")
        return {"results": summaries, **stats.describe(), "wall_s": time.monotonic() - t0}

    return run


# (label, flights, composed) of the collect pairs
COLLECT_PAIRS = (
    (f"collect --flights {COLLECT_FLIGHTS}", COLLECT_FLIGHTS, True),
    (f"collect --flights {COLLECT_FLIGHTS} --separate-processes", COLLECT_FLIGHTS, False),
    ("collect --flights 24", 24, True),
)


def _pair(
    name: str, run: Callable[[Execution, Path], dict[str, Any]], workers: int, tmp: Path, loop: int
) -> dict[str, Any]:
    ceiling = machine_ceiling(workers, repeats=3, loop=loop)
    serial = run(SERIAL, tmp / f"{name}_serial")
    parallel = run(Execution(workers=workers), tmp / f"{name}_w{workers}")
    return {
        "serial_s": serial["wall_s"],
        "parallel_s": parallel["wall_s"],
        "speedup": serial["wall_s"] / parallel["wall_s"],
        "engine_start_s": parallel.get("engine_start_s"),
        "utilisation": parallel.get("utilisation"),
        "differences": same_results(serial["results"], parallel["results"]),
        "ceiling": ceiling,
    }


def run_scale_bench(*, quick: bool = False, workers: int = 2, out: Path | None = None) -> dict[str, Any]:
    """Run the pairs, print their table, write JSON to ``out``; returns the figures."""
    results: dict[str, Any] = {"machine": machine_description(), "workers": workers, "pairs": {}}
    with tempfile.TemporaryDirectory(prefix="nnmpc-bench-scale-") as tmp:
        if quick:
            results["pairs"]["6 in-process flights of 7 s"] = _pair(
                "quick", lambda e, _: _quick_pair(e), workers, Path(tmp), 1_000_000
            )
        else:
            results["pairs"]["experiment paper --quick"] = _pair(
                "experiment", _experiment_pair, workers, Path(tmp), CEILING_LOOP
            )
            if os.environ.get("ROS_DOMAIN_ID", "").strip():
                print("bench scale: ROS_DOMAIN_ID is set: the collect pair is left out", file=sys.stderr)
            else:
                for i, (label, flights, compose) in enumerate(COLLECT_PAIRS):
                    pair = _pair(f"collect{i}", _collect_pair(flights, compose), workers, Path(tmp), CEILING_LOOP)
                    results["pairs"][label] = pair
    print(format_scale_table(results))
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(results, indent=2))
        print(f"wrote {out}")
    return results


def format_scale_table(results: dict[str, Any]) -> str:
    w = results["workers"]
    lines = [f"nnmpc bench scale on {results['machine']}: serial against {w} workers (a local Ray instance)", ""]
    head = (
        f"{'run':<46}{'serial s':>10}{f'{w} workers s':>14}{'speed-up':>10}{'ceiling':>9}{'Ray start s':>13}"
        f"{'busy':>7}  same"
    )
    lines += [head, "-" * len(head)]
    for name, p in results["pairs"].items():
        busy = f"{p['utilisation'] * 100:.0f} %" if p["utilisation"] is not None else "-"
        start = f"{p['engine_start_s']:.1f}" if p["engine_start_s"] is not None else "-"
        same = "yes" if not p["differences"] else f"no: {', '.join(p['differences'][:4])}"
        ceiling = f"{p['ceiling']['ceiling']:.2f}x" if p.get("ceiling") else "-"
        lines.append(
            f"{name:<46}{p['serial_s']:>10.1f}{p['parallel_s']:>14.1f}{p['speedup']:>9.2f}x{ceiling:>9}{start:>13}"
            f"{busy:>7}  {same}"
        )
    lines += [
        "",
        f"ceiling: what {w} CPU-bound Python processes at once did against one alone just before the pair (the median "
        f"of 3; {w}x on cores of their own): the most any run could have gained then",
    ]
    return "\n".join(lines)
