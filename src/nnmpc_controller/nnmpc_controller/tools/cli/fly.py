"""``nnmpc fly``: one simulated flight through the ROS 2 graph, recorded to MCAP."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from nnmpc_controller.controllers import CONTROLLERS
from nnmpc_controller.errors import FlightSpecError
from nnmpc_controller.tools.cli.defaults import add_vehicle_options, field_default, number
from nnmpc_controller.tools.launcher import MODES, FlightError, FlightSpec, fly
from nnmpc_controller.tools.params_files import read_params_file
from traj_gen import TRAJECTORIES, TrajectoryError

__all__ = ["add_parser", "flight_summary", "parse_params", "run"]

_EPILOG = (
    "examples:\n"
    "  nnmpc fly --trajectory rd1 --duration 30 --bag bags/rd1.mcap          # the NNMPC, shipped model\n"
    "  nnmpc fly --trajectory rd2 --controller mpc-oracle --bag bags/rd2_oracle.mcap\n"
    "  nnmpc fly --model path/to/my_model --param nnmpc_controller:mpc.horizon:=30\n"
    "  nnmpc fly --trajectory rd3 --time-scale 0.75 --mode realtime --duration 20\n"
    "  nnmpc fly --param quad_sim:A_k:=0.0          # aerodynamics off\n"
    "  nnmpc fly --params-file my_params.yaml       # a ROS 2 parameter file for the nodes (--param overrides it)\n"
    "  nnmpc fly --plant rotorpy --vehicle hummingbird --rate-hz 100 --controller rotorpy-se3 --trajectory circle\n"
    f"\ntrajectories: {', '.join(TRAJECTORIES)}\ncontrollers: {', '.join(CONTROLLERS)}"
)


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``fly``; its defaults are :class:`FlightSpec`'s."""
    p = subparsers.add_parser(
        "fly",
        help="fly one simulated flight through the ROS 2 graph and record it to MCAP",
        description="Start recorder, traj_gen, controller and quad_sim as processes; fly; stop them cleanly.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=_EPILOG,
    )
    d = {
        name: field_default(FlightSpec, name)
        for name in ("trajectory", "controller", "duration", "mode", "bag", "time_scale", "model", "plant", "rate_hz")
    }
    add_vehicle_options(p, plant=d["plant"], rate_hz=d["rate_hz"])
    p.add_argument(
        "--trajectory", default=d["trajectory"], help=f"reference trajectory name (default {d['trajectory']})"
    )
    p.add_argument("--controller", default=d["controller"], help=f"controller name (default {d['controller']})")
    p.add_argument(
        "--model", default=d["model"], help="model artifact folder for nnmpc / nmpc-node (default: the shipped model)"
    )
    p.add_argument(
        "--duration", type=float, default=d["duration"], help=f"simulated seconds (default {number(d['duration'])})"
    )
    p.add_argument("--mode", default=d["mode"], choices=MODES, help=f"sim pacing (default {d['mode']})")
    p.add_argument("--bag", default=str(d["bag"]), help=f"output MCAP file (default {d['bag']})")
    p.add_argument(
        "--time-scale",
        type=float,
        default=d["time_scale"],
        help=f"trajectory time scale (default {number(d['time_scale'])})",
    )
    p.add_argument(
        "--param", action="append", default=[], metavar="NODE:NAME:=VALUE", help="extra ROS parameter for a node"
    )
    p.add_argument(
        "--params-file",
        metavar="FILE",
        help="a ROS 2 parameter file for the graph's nodes (as --param entries; --param overrides it)",
    )
    p.add_argument(
        "--viz",
        action="store_true",
        help="also serve the flight live to Foxglove (ws://127.0.0.1:PORT; layout docs/foxglove/nnmpc.json)",
    )
    p.add_argument(
        "--viz-port",
        type=int,
        default=field_default(FlightSpec, "viz_port"),
        metavar="PORT",
        help=f"the live view's port (default {field_default(FlightSpec, 'viz_port')})",
    )
    p.add_argument(
        "--compose",
        action="store_true",
        default=field_default(FlightSpec, "compose"),
        help="run the four nodes in one process (a component container): the same topics and bag, about "
        "1.5x less CPU; a crash of one node then ends them all (default: a process per node)",
    )
    p.add_argument("--metrics", help="also write the flight's metrics as JSON here")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def flight_summary(bag: Path) -> dict[str, object]:
    """The report's metrics of one flight, with the bag's per-topic message counts."""
    from nnmpc_controller.analysis.report import flight_metrics
    from nnmpc_controller.bags.reader import read_flight

    flight = read_flight(bag)
    return {**flight_metrics(flight), "topic_counts": flight.counts}


def parse_params(entries: list[str]) -> dict[str, dict[str, str]]:
    """``NODE:NAME:=VALUE`` entries as ``{node: {name: value}}``; exits naming a malformed one."""
    params: dict[str, dict[str, str]] = {}
    for entry in entries:
        node, sep, rest = entry.partition(":")
        name, sep2, value = rest.partition(":=")
        if not sep or not sep2 or not node or not name:
            raise SystemExit(f"nnmpc fly: --param {entry!r} is not NODE:NAME:=VALUE")
        params.setdefault(node, {})[name] = value
    return params


def _params(args: argparse.Namespace) -> dict[str, dict[str, str]]:
    """The --params-file's entries, then --param's on top (FlightSpecError: a bad file)."""
    params = read_params_file(Path(args.params_file)) if args.params_file else {}
    for node, extra in parse_params(args.param).items():
        params.setdefault(node, {}).update(extra)
    return params


def run(args: argparse.Namespace) -> int:
    """Fly; print the metrics as JSON. 0 done, 1 failed, 2 refused before starting, 130 interrupted."""
    try:
        params = _params(args)
    except FlightSpecError as exc:
        print(f"nnmpc fly: {exc}", file=sys.stderr)
        return 2
    spec = FlightSpec(
        trajectory=args.trajectory,
        controller=args.controller,
        duration=args.duration,
        mode=args.mode,
        bag=Path(args.bag),
        time_scale=args.time_scale,
        params=params,
        model=args.model,
        vehicle=args.vehicle,
        plant=args.plant,
        rate_hz=args.rate_hz,
        viz=args.viz,
        viz_port=args.viz_port,
        compose=args.compose,
    )
    try:
        spec.validate()
    except (FlightSpecError, TrajectoryError) as exc:
        print(f"nnmpc fly: {exc}", file=sys.stderr)
        return 2
    print(
        f"nnmpc fly: {spec.trajectory} with '{spec.controller}' on {spec.vehicle} ({spec.plant} plant, "
        f"{spec.rate_hz:g} Hz) for {spec.duration:g} s ({spec.mode}) -> {spec.bag}"
        + (f"; live view on ws://127.0.0.1:{spec.served_port}" if spec.viz else ""),
        file=sys.stderr,
    )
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
