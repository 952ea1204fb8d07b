"""The ``nnmpc`` command: one entry point with a subcommand per job (DESIGN.md §8)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from traj_gen import TRAJECTORIES, TrajectoryError

from .controllers import CONTROLLERS

__all__ = ["main", "flight_summary"]


def flight_summary(bag: Path) -> dict[str, object]:
    """The report's metrics of one flight, with the bag's per-topic message counts."""
    from .bagread import read_flight
    from .report import flight_metrics

    flight = read_flight(bag)
    return {**flight_metrics(flight), "topic_counts": flight.counts}


def _parse_params(entries: list[str]) -> dict[str, dict[str, str]]:
    params: dict[str, dict[str, str]] = {}
    for entry in entries:
        node, sep, rest = entry.partition(":")
        name, sep2, value = rest.partition(":=")
        if not sep or not sep2 or not node or not name:
            raise SystemExit(f"nnmpc fly: --param {entry!r} is not NODE:NAME:=VALUE")
        params.setdefault(node, {})[name] = value
    return params


def _cmd_fly(args: argparse.Namespace) -> int:
    from .launcher import FlightError, FlightSpec, fly

    spec = FlightSpec(
        trajectory=args.trajectory,
        controller=args.controller,
        duration=args.duration,
        mode=args.mode,
        bag=Path(args.bag),
        time_scale=args.time_scale,
        params=_parse_params(args.param),
    )
    print(f"nnmpc fly: {spec.trajectory} with '{spec.controller}' for {spec.duration:g} s ({spec.mode}) -> {spec.bag}", file=sys.stderr)
    try:
        result = fly(spec, progress=not args.quiet)
    except (FlightError, TrajectoryError) as exc:
        print(f"nnmpc fly: FAILED: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"\nnnmpc fly: interrupted; nodes stopped, bag finalised: {spec.bag}", file=sys.stderr)
        return 130
    metrics = flight_summary(result.bag)
    metrics["wall_s"] = round(result.wall_seconds, 3)
    metrics["real_time_factor"] = round(spec.duration / result.wall_seconds, 2)
    print(json.dumps(metrics, indent=2))
    if args.metrics:
        Path(args.metrics).parent.mkdir(parents=True, exist_ok=True)
        Path(args.metrics).write_text(json.dumps(metrics, indent=2))
    print(
        f"nnmpc fly: done in {result.wall_seconds:.1f} s wall (x{metrics['real_time_factor']} real time); "
        f"position RMSE {metrics['position_rmse_m']:.3f} m, after 5 s {metrics['position_rmse_after_5s_m']:.3f} m; bag {result.bag}",
        file=sys.stderr,
    )
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from .bagread import BagReadError
    from .report import write_report

    try:
        result = write_report([Path(b) for b in args.bags], Path(args.out), progress=not args.quiet)
    except BagReadError as exc:
        print(f"nnmpc report: FAILED: {exc}", file=sys.stderr)
        return 1
    for name, m in result.metrics.items():
        print(f"  {name}: position RMSE {m['position_rmse_m']:.3f} m, after 5 s {m['position_rmse_after_5s_m']:.3f} m, "
              f"max {m['position_max_error_m']:.3f} m")
    print(f"nnmpc report: {result.report} ({len(result.figures)} figures, metrics.json)")
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    from .bagread import BagReadError
    from .replay import ReplaySpec, replay

    try:
        spec = ReplaySpec(Path(args.bag), rate=args.rate, topics=tuple(args.topics), loop=args.loop, clock=args.clock)
        sent = replay(spec, progress=not args.quiet)
    except (BagReadError, ValueError) as exc:
        print(f"nnmpc replay: FAILED: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\nnnmpc replay: interrupted", file=sys.stderr)
        return 130
    print(f"nnmpc replay: sent {sent} messages from {args.bag}", file=sys.stderr)
    return 0


def _cmd_recover(args: argparse.Namespace) -> int:
    from .bagread import BagReadError, recover_bag

    try:
        counts = recover_bag(Path(args.bag), Path(args.out))
    except BagReadError as exc:
        print(f"nnmpc recover: FAILED: {exc}", file=sys.stderr)
        return 1
    summary = ", ".join(f"{t}={n}" for t, n in sorted(counts.items()))
    print(f"nnmpc recover: wrote {sum(counts.values())} messages to {args.out}: {summary}", file=sys.stderr)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench import run_bench

    return run_bench(quick=args.quick, out=Path(args.out) if args.out else None)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nnmpc",
        description="Neural-ODE MPC flight stack for a simulated quadrotor (ROS 2 Jazzy).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  nnmpc fly --trajectory rd1 --duration 30 --bag bags/rd1.mcap\n  nnmpc report bags/rd1.mcap --out bags/rd1_report\n  nnmpc bench",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    fly = sub.add_parser(
        "fly",
        help="fly one simulated flight through the ROS 2 graph and record it to MCAP",
        description="Start recorder, traj_gen, controller and quad_sim as processes; fly; stop them cleanly.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "examples:\n"
            "  nnmpc fly --trajectory rd1 --controller geometric --duration 30 --bag bags/rd1.mcap\n"
            "  nnmpc fly --trajectory rd3 --time-scale 0.75 --mode realtime --duration 20\n"
            "  nnmpc fly --param quad_sim:A_k:=0.0          # aerodynamics off\n"
            f"\ntrajectories: {', '.join(TRAJECTORIES)}\ncontrollers: {', '.join(CONTROLLERS)}"
        ),
    )
    fly.add_argument("--trajectory", default="rd1", help="reference trajectory name (default rd1)")
    fly.add_argument("--controller", default="geometric", help="controller name (default geometric)")
    fly.add_argument("--duration", type=float, default=30.0, help="simulated seconds (default 30)")
    fly.add_argument("--mode", default="lockstep", choices=("lockstep", "realtime"), help="sim pacing (default lockstep)")
    fly.add_argument("--bag", default="bags/flight.mcap", help="output MCAP file (default bags/flight.mcap)")
    fly.add_argument("--time-scale", type=float, default=1.0, help="trajectory time scale (default 1)")
    fly.add_argument("--param", action="append", default=[], metavar="NODE:NAME:=VALUE", help="extra ROS parameter for a node")
    fly.add_argument("--metrics", help="also write the flight's metrics as JSON here")
    fly.add_argument("--quiet", action="store_true", help="no progress bar")
    fly.set_defaults(func=_cmd_fly)
    report = sub.add_parser(
        "report",
        help="metrics, figures and a one-page report of one or more flight bags",
        description="Read flight bags; write metrics.json, PNG figures and report.md. Several bags are compared side by side.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  nnmpc report bags/demo.mcap --out bags/demo_report\n  nnmpc report bags/a.mcap bags/b.mcap --out out/compare",
    )
    report.add_argument("bags", nargs="+", metavar="BAG", help="MCAP flight bags")
    report.add_argument("--out", required=True, help="output folder")
    report.add_argument("--quiet", action="store_true", help="no progress lines")
    report.set_defaults(func=_cmd_report)
    rep = sub.add_parser(
        "replay",
        help="republish a bag's messages on their topics with the recorded timing",
        description="Republish a recorded flight (serialized, as recorded) paced by its log times.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "examples:\n  nnmpc replay bags/demo.mcap\n  nnmpc replay bags/demo.mcap --rate 5 --topics /quad/odom /quad/reference\n"
            "  nnmpc replay bags/demo.mcap --clock --loop   # drive /clock from the bag, forever"
        ),
    )
    rep.add_argument("bag", metavar="BAG")
    rep.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    rep.add_argument("--topics", nargs="+", default=[], metavar="TOPIC", help="only these topics")
    rep.add_argument("--loop", action="store_true", help="start again at the end, until interrupted")
    rep.add_argument("--clock", action="store_true", help="publish /clock from the log times (the bag's own /clock is left out)")
    rep.add_argument("--quiet", action="store_true", help="no progress line")
    rep.set_defaults(func=_cmd_replay)
    rec = sub.add_parser(
        "recover",
        help="rewrite the readable part of an unfinished bag (a killed recorder's) as a finished one",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  nnmpc recover bags/crashed.mcap --out bags/crashed.fixed.mcap",
    )
    rec.add_argument("bag", metavar="BAG")
    rec.add_argument("--out", required=True, help="the finished MCAP to write")
    rec.set_defaults(func=_cmd_recover)
    bench = sub.add_parser(
        "bench",
        help="measure simulator, controller and lockstep-graph speed (p50/p99)",
        epilog="examples:\n  nnmpc bench\n  nnmpc bench --quick --out out/bench.json",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    bench.add_argument("--quick", action="store_true", help="fewer repetitions")
    bench.add_argument("--out", help="also write the figures as JSON here")
    bench.set_defaults(func=_cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
