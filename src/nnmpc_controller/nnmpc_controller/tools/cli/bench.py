"""``nnmpc bench`` and ``nnmpc bench controllers``: speed of the parts, and every controller's speed and tracking."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path

from nnmpc_controller.analysis.bench import run_bench
from nnmpc_controller.analysis.bench_controllers import ControllerBenchSpec, run_controller_bench
from nnmpc_controller.analysis.bench_viz import DEFAULT_VIEWER
from nnmpc_controller.analysis.speed_sweep import SWEEP_WINDS, SweepSpec, run_speed_sweep
from nnmpc_controller.execution import Execution, JobsFailed
from nnmpc_controller.tools.cli.defaults import (
    add_execution_options,
    add_vehicle_options,
    execution_from,
    field_default,
    number,
)
from quad_common.vehicle import DEFAULT_VEHICLE

__all__ = ["QUICK_DURATION_S", "QUICK_TIMING_TICKS", "add_parser", "run"]

# ``bench controllers --quick``: shorter flights and fewer timed ticks than ControllerBenchSpec's defaults.
QUICK_DURATION_S = 10.0
QUICK_TIMING_TICKS = 60

_DESCRIPTION = (
    "nnmpc bench: dynamics call, simulator tick, baseline tick and a lockstep graph flight.\n"
    "nnmpc bench controllers: every controller's compute time on one state sequence (single-threaded,\n"
    "ratios to nnmpc) and its tracking RMSE on rd1, rd2, rd3 with aerodynamics on; checks the targets.\n"
    "nnmpc bench viz: the NNMPC's tick time in realtime flights without and with the live view and a\n"
    "Foxglove viewer connected (p50/p99, ratio).\n"
    "nnmpc bench scale: serial against --workers N (at least 2) on a local Ray instance, back to back:\n"
    "experiment paper --quick and collect --flights 8 (wall times, speed-up, whether the results are the same)."
)
_EPILOG = (
    "examples:\n  nnmpc bench\n  nnmpc bench --quick --out out/bench.json\n"
    "  nnmpc bench controllers --out bags/bench_controllers.json\n"
    "  nnmpc bench controllers --controllers nnmpc,mpc-oracle --trajectories rd1 --duration 20\n"
    "  nnmpc bench controllers --vehicle hummingbird --plant rotorpy --rate-hz 100 --speeds 2 4 8\n"
    "  nnmpc bench controllers --vehicle hummingbird --plant rotorpy --speeds 6 --wind dryden --seeds 0 1 2 3 4\n"
    "  nnmpc bench viz --out bags/bench_viz.json\n"
    "  nnmpc bench scale --out bags/bench_scale.json"
)


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``bench``; the ``controllers`` options' defaults are :class:`ControllerBenchSpec`'s."""
    p = subparsers.add_parser(
        "bench",
        help="measure speed (p50/p99): the parts and the graph, or every controller with its tracking",
        description=_DESCRIPTION,
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    duration = field_default(ControllerBenchSpec, "duration")
    p.add_argument(
        "what",
        nargs="?",
        default="parts",
        choices=("parts", "controllers", "viz", "scale"),
        help="what to measure (default parts)",
    )
    p.add_argument(
        "--controllers",
        default=",".join(field_default(ControllerBenchSpec, "controllers")),
        help="controllers: comma-separated names",
    )
    p.add_argument(
        "--trajectories",
        default=",".join(field_default(ControllerBenchSpec, "trajectories")),
        help="controllers: comma-separated trajectories",
    )
    p.add_argument(
        "--duration", type=float, default=duration, help=f"controllers: seconds per flight (default {number(duration)})"
    )
    p.add_argument(
        "--model",
        default=field_default(ControllerBenchSpec, "model"),
        help="controllers: model folder for nnmpc / nmpc-node (default: shipped)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"fewer repetitions (controllers: {number(QUICK_DURATION_S)} s flights, {QUICK_TIMING_TICKS} ticks)",
    )
    add_vehicle_options(p)
    _add_sweep_options(p)
    p.add_argument(
        "--viewer",
        default=str(DEFAULT_VIEWER),
        metavar="CLIENT_MJS",
        help=f"viz: the Foxglove client script (default {DEFAULT_VIEWER}, from this folder)",
    )
    p.add_argument("--out", help="also write the figures as JSON here")
    add_execution_options(p)
    p.set_defaults(func=run)
    return p


def _add_sweep_options(p: argparse.ArgumentParser) -> None:
    """``bench controllers``' speed-sweep options; their defaults are :class:`SweepSpec`'s."""
    p.add_argument(
        "--plant", default=field_default(SweepSpec, "plant"), help="controllers sweep: the plant (builtin, rotorpy)"
    )
    p.add_argument(
        "--rate-hz",
        type=float,
        default=field_default(SweepSpec, "rate_hz"),
        help=f"controllers sweep: loop rate [Hz] (default {number(field_default(SweepSpec, 'rate_hz'))})",
    )
    p.add_argument(
        "--speeds",
        type=float,
        nargs="+",
        default=None,
        metavar="V",
        help="controllers: fly a speed sweep instead (circle/lemniscate at these peak speeds [m/s]); "
        "also chosen by any --vehicle other than the paper's or --plant rotorpy",
    )
    p.add_argument(
        "--wind",
        default=field_default(SweepSpec, "wind"),
        choices=SWEEP_WINDS,
        help="controllers sweep on --plant rotorpy: dryden flies RotorPy's Dryden gusts (its defaults), "
        "once per --seeds (default none)",
    )
    p.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=list(field_default(SweepSpec, "seeds")),
        metavar="S",
        help="controllers sweep: the plant's seeds (the gusts'); a cell is the mean over them (default 0)",
    )


def run(args: argparse.Namespace) -> int:
    """Run the chosen benchmark; its exit status (2: a bad ``controllers`` option)."""
    out = Path(args.out) if args.out else None
    try:
        execution = execution_from(args)
        if out is not None:
            _check_writable(out)
    except ValueError as exc:
        print(f"nnmpc bench: {exc}", file=sys.stderr)
        return 2
    if args.what == "scale":
        from nnmpc_controller.analysis.bench_scale import run_scale_bench

        if execution.address is not None:
            print("nnmpc bench scale: measures a local Ray instance; --ray-address does not apply", file=sys.stderr)
            return 2
        run_scale_bench(quick=args.quick, workers=max(2, execution.workers), out=out)
        return 0
    if not execution.serial and args.what != "controllers":
        print(
            f"nnmpc bench {args.what or ''}: --workers and --ray-address are for `bench controllers` "
            "(the other benchmarks time one thing alone on the machine)",
            file=sys.stderr,
        )
        return 2
    if args.what == "viz":
        from nnmpc_controller.analysis.bench_viz import run_viz_bench

        return run_viz_bench(quick=args.quick, out=out, viewer=Path(args.viewer))
    swept = args.wind != "none" or tuple(args.seeds) != field_default(SweepSpec, "seeds")
    if args.what == "controllers" and (
        swept or args.speeds or args.vehicle != DEFAULT_VEHICLE or args.plant != "builtin"
    ):
        return _sweep(args, out, execution)
    if args.what == "controllers":
        try:
            spec = ControllerBenchSpec(
                controllers=tuple(args.controllers.split(",")),
                trajectories=tuple(args.trajectories.split(",")),
                duration=QUICK_DURATION_S if args.quick else args.duration,
                timing_ticks=QUICK_TIMING_TICKS if args.quick else field_default(ControllerBenchSpec, "timing_ticks"),
                model=args.model,
            )
        except ValueError as exc:
            print(f"nnmpc bench controllers: {exc}", file=sys.stderr)
            return 2
        return _run_jobs_command(lambda: run_controller_bench(spec, out=out, execution=execution))
    return run_bench(quick=args.quick, out=out)


def _check_writable(out: Path) -> None:
    """Refuse an ``--out`` that cannot take the JSON before minutes of measuring, not after them. Folders that
    do not exist yet are fine: the benchmarks create them.

    Raises:
        ValueError: ``out`` is a directory, a file stands where a folder above it would be, or the nearest
            existing folder above it is not writable.
    """
    if out.is_dir():
        raise ValueError(f"--out {out} is a directory; give a file name, e.g. {out / 'bench.json'}")
    above = out.absolute().parent
    while not above.exists():
        above = above.parent
    if not above.is_dir():
        raise ValueError(f"--out {out}: {above} is a file, not a folder")
    if not os.access(above, os.W_OK):
        raise ValueError(f"--out {out}: {above} is not writable")


def _sweep(args: argparse.Namespace, out: Path | None, execution: Execution) -> int:
    """``bench controllers`` as a speed sweep on any vehicle and plant (:mod:`~nnmpc_controller.analysis.speed_sweep`)."""
    given = args.controllers != ",".join(field_default(ControllerBenchSpec, "controllers"))
    shapes = args.trajectories != ",".join(field_default(ControllerBenchSpec, "trajectories"))
    sweep_s = field_default(SweepSpec, "duration")
    try:
        spec = SweepSpec(
            vehicle=args.vehicle,
            plant=args.plant,
            rate_hz=args.rate_hz,
            controllers=tuple(args.controllers.split(",")) if given else field_default(SweepSpec, "controllers"),
            shapes=tuple(args.trajectories.split(",")) if shapes else field_default(SweepSpec, "shapes"),
            speeds=tuple(args.speeds) if args.speeds else field_default(SweepSpec, "speeds"),
            duration=QUICK_DURATION_S
            if args.quick
            else (args.duration if args.duration != field_default(ControllerBenchSpec, "duration") else sweep_s),
            model=args.model,
            wind=args.wind,
            seeds=tuple(args.seeds),
        )
    except ValueError as exc:
        print(f"nnmpc bench controllers: {exc}", file=sys.stderr)
        return 2
    return _run_jobs_command(lambda: run_speed_sweep(spec, out=out, execution=execution))


def _run_jobs_command(run_all: Callable[[], object]) -> int:
    """0 when every flight flew; 1 (each failed flight named) when some failed after their retry."""
    try:
        run_all()
    except JobsFailed as exc:
        print(f"nnmpc bench controllers: FAILED: {exc}", file=sys.stderr)
        return 1
    return 0
