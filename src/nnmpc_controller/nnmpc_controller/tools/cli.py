"""The ``nnmpc`` command: one entry point with a subcommand per job (DESIGN.md §8)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from traj_gen import TRAJECTORIES, TrajectoryError

from nnmpc_controller.controllers import CONTROLLERS, DEFAULT_CONTROLLER

__all__ = ["main", "flight_summary"]


def flight_summary(bag: Path) -> dict[str, object]:
    """The report's metrics of one flight, with the bag's per-topic message counts."""
    from nnmpc_controller.bags.reader import read_flight
    from nnmpc_controller.analysis.report import flight_metrics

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
    from nnmpc_controller.tools.launcher import FlightError, FlightSpec, fly

    spec = FlightSpec(
        trajectory=args.trajectory,
        controller=args.controller,
        duration=args.duration,
        mode=args.mode,
        bag=Path(args.bag),
        time_scale=args.time_scale,
        params=_parse_params(args.param),
        model=args.model,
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
    from nnmpc_controller.bags.reader import BagReadError
    from nnmpc_controller.analysis.report import write_report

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
    from nnmpc_controller.bags.reader import BagReadError
    from nnmpc_controller.bags.replay import ReplaySpec, replay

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
    from nnmpc_controller.bags.reader import BagReadError, recover_bag

    try:
        counts = recover_bag(Path(args.bag), Path(args.out))
    except BagReadError as exc:
        print(f"nnmpc recover: FAILED: {exc}", file=sys.stderr)
        return 1
    summary = ", ".join(f"{t}={n}" for t, n in sorted(counts.items()))
    print(f"nnmpc recover: wrote {sum(counts.values())} messages to {args.out}: {summary}", file=sys.stderr)
    return 0


def _cmd_collect(args: argparse.Namespace) -> int:
    from nnmpc_controller.bags.reader import BagReadError
    from nnmpc_controller.learning.collect import CollectSpec, collect
    from nnmpc_controller.tools.launcher import FlightError

    try:
        spec = CollectSpec(
            out=Path(args.out), flights=args.flights, seed=args.seed, duration=args.duration, dither_std=args.dither,
            v_max=tuple(args.v_max), a_max=tuple(args.a_max), yaw_amplitude=args.yaw_amplitude, f_max=args.f_max,
            xy_span=args.xy_span, z_center=args.z_center, z_amplitude=args.z_amplitude, controller=args.controller,
            model=args.model,
            aerodynamics=not args.no_aero,
        )
        flights = collect(spec, progress=not args.quiet)
    except (ValueError, FlightError, BagReadError, OSError) as exc:
        print(f"nnmpc collect: FAILED: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\nnnmpc collect: interrupted; the bags written so far are complete", file=sys.stderr)
        return 130
    ticks = sum(f["ticks"] for f in flights)
    peak = max(f["peak_speed_mps"] for f in flights)
    print(f"nnmpc collect: {len(flights)} flights, {ticks} ticks ({ticks * 0.1 / 60:.1f} min), peak speed {peak:.1f} m/s -> {args.out}",
          file=sys.stderr)
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from nnmpc_controller.learning.artifact import ModelArtifactError
    from nnmpc_controller.bags.reader import BagReadError
    from nnmpc_controller.learning.dataset import DatasetError
    from nnmpc_controller.learning.training import TrainConfig, train_artifact

    try:
        config = TrainConfig(
            structure=args.structure, hidden=tuple(args.hidden), window=args.window, stride=args.stride, substeps=args.substeps,
            batch_size=args.batch_size, learning_rate=args.lr, weight_decay=args.weight_decay,
            warm_start_steps=args.warm_start_steps, curriculum=tuple(args.curriculum), max_epochs=args.max_epochs,
            patience=args.patience, max_minutes=args.max_minutes, seed=args.seed, threads=args.threads,
            init=str(args.init) if args.init else "",
        )
        out, result = train_artifact(args.data, Path(args.out), config, split_seed=args.split_seed, progress=not args.quiet)
    except (ValueError, DatasetError, BagReadError, ModelArtifactError, OSError) as exc:
        print(f"nnmpc train: FAILED: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"\nnnmpc train: interrupted; the last checkpoint is in {Path(args.out) / 'checkpoints'}", file=sys.stderr)
        return 130
    print(f"nnmpc train: {result.stopped}; best validation loss {result.best_validation:.5f} "
          f"in {result.seconds / 60:.1f} min -> {out}", file=sys.stderr)
    return 0


def _cmd_eval_model(args: argparse.Namespace) -> int:
    from nnmpc_controller.learning.artifact import ModelArtifactError
    from nnmpc_controller.bags.reader import BagReadError
    from nnmpc_controller.learning.dataset import DatasetError
    from nnmpc_controller.learning.evaluation import eval_model

    try:
        result = eval_model(args.model, args.data, Path(args.out), stride=args.stride, store_in_artifact=args.store)
    except (DatasetError, BagReadError, ModelArtifactError, OSError) as exc:
        print(f"nnmpc eval-model: FAILED: {exc}", file=sys.stderr)
        return 1
    m = result.metrics
    if m["bags_seen_in_training"]:
        print(f"nnmpc eval-model: WARNING: {len(m['bags_seen_in_training'])} bag(s) were used in training: "
              f"{', '.join(m['bags_seen_in_training'])}", file=sys.stderr)
    horizons = m["horizons_s"]
    print(f"open-loop mean error on {m['errors']['neural']['n_starts']} start states, model {m['model_id']}")
    print(f"{'group':<10}{'model':<9}" + "".join(f"{f'{h:g} s':>11}" for h in horizons))
    for group in ("position", "attitude", "velocity", "rates"):
        for name in ("neural", "nominal", "true"):
            row = m["errors"][name][group]
            cells = [row[f"{h:g}"]["mean"] for h in horizons]
            print(f"{group:<10}{name:<9}" + "".join(f"{'n/a' if v is None else f'{v:.4g}':>11}" for v in cells) + f"  {row['unit']}")
    ratio = m.get("position_error_1s_ratio_nominal_over_neural")
    if ratio is not None:
        print(f"1 s position error, nominal / neural: {ratio:.2f}x")
    print(f"nnmpc eval-model: {result.json_path} and {len(result.figures)} figures", file=sys.stderr)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    out = Path(args.out) if args.out else None
    if args.what == "controllers":
        from nnmpc_controller.analysis.bench_controllers import ControllerBenchSpec, run_controller_bench

        try:
            spec = ControllerBenchSpec(
                controllers=tuple(args.controllers.split(",")),
                trajectories=tuple(args.trajectories.split(",")),
                duration=10.0 if args.quick else args.duration,
                timing_ticks=60 if args.quick else 300,
                model=args.model,
            )
        except ValueError as exc:
            print(f"nnmpc bench controllers: {exc}", file=sys.stderr)
            return 2
        run_controller_bench(spec, out=out)
        return 0
    from nnmpc_controller.analysis.bench import run_bench

    return run_bench(quick=args.quick, out=out)


def _cmd_experiment(args: argparse.Namespace) -> int:
    from nnmpc_controller.analysis.experiments import PaperExperimentSpec, run_paper_experiments, update_readme

    try:
        spec = PaperExperimentSpec(
            quick=args.quick, seed=args.seed, retrain=args.retrain, data=tuple(args.data), train_minutes=args.train_minutes,
            model=args.model,
        )
    except ValueError as exc:
        print(f"nnmpc experiment paper: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    try:
        run_paper_experiments(spec, out, progress=not args.quiet)
        if args.readme:
            update_readme(Path(args.readme), out)
            print(f"nnmpc experiment paper: updated the generated Results block of {args.readme}", file=sys.stderr)
    except (FileNotFoundError, ValueError, OSError) as exc:
        print(f"nnmpc experiment paper: FAILED: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\nnnmpc experiment paper: interrupted; no results written", file=sys.stderr)
        return 130
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nnmpc",
        description="Neural-ODE MPC flight stack for a simulated quadrotor (ROS 2 Jazzy).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "examples:\n  nnmpc fly --trajectory rd1 --duration 30 --bag bags/rd1.mcap\n  nnmpc report bags/rd1.mcap --out bags/rd1_report\n"
            "  nnmpc collect --out bags/train && nnmpc train --data bags/train --out models/mine\n  nnmpc bench"
        ),
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    fly = sub.add_parser(
        "fly",
        help="fly one simulated flight through the ROS 2 graph and record it to MCAP",
        description="Start recorder, traj_gen, controller and quad_sim as processes; fly; stop them cleanly.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "examples:\n"
            "  nnmpc fly --trajectory rd1 --duration 30 --bag bags/rd1.mcap          # the NNMPC, shipped model\n"
            "  nnmpc fly --trajectory rd2 --controller mpc-oracle --bag bags/rd2_oracle.mcap\n"
            "  nnmpc fly --model path/to/my_model --param nnmpc_controller:mpc.horizon:=30\n"
            "  nnmpc fly --trajectory rd3 --time-scale 0.75 --mode realtime --duration 20\n"
            "  nnmpc fly --param quad_sim:A_k:=0.0          # aerodynamics off\n"
            f"\ntrajectories: {', '.join(TRAJECTORIES)}\ncontrollers: {', '.join(CONTROLLERS)}"
        ),
    )
    fly.add_argument("--trajectory", default="rd1", help="reference trajectory name (default rd1)")
    fly.add_argument("--controller", default=DEFAULT_CONTROLLER, help=f"controller name (default {DEFAULT_CONTROLLER})")
    fly.add_argument("--model", help="model artifact folder for nnmpc / nmpc-node (default: the shipped model)")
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
    col = sub.add_parser(
        "collect",
        help="record excitation flights (baseline controller, random trajectories, input dither) for training",
        description="Fly seeded excitation flights through the graph, each recorded to DIR/excite_SEED.mcap.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "examples:\n  nnmpc collect --out bags/train --flights 24 --seed 0\n  nnmpc collect --out /tmp/few --flights 2 --duration 20\n"
            "  nnmpc collect --out bags/train_nnmpc --flights 12 --seed 200 --controller nnmpc --v-max 10 14 --a-max 5 8 \\\n"
            "      --f-max 0.25 --xy-span 10 --z-center 14 --z-amplitude 12     # flown by the NNMPC, near its envelope"
        ),
    )
    col.add_argument("--out", required=True, metavar="DIR", help="folder for the bags")
    col.add_argument("--flights", type=int, default=24, help="number of flights (default 24)")
    col.add_argument("--seed", type=int, default=0, help="first seed; flight i uses seed + i (default 0)")
    col.add_argument("--duration", type=float, default=60.0, help="simulated seconds per flight (default 60)")
    col.add_argument("--dither", type=float, default=0.4, help="std of the rotor-input dither (default 0.4)")
    col.add_argument("--v-max", type=float, nargs=2, default=(6.0, 10.0), metavar=("LOW", "HIGH"),
                     help="speed bound drawn per flight (default 6 10 m/s; flights peak at about half of it)")
    col.add_argument("--a-max", type=float, nargs=2, default=(3.0, 6.0), metavar=("LOW", "HIGH"), help="acceleration bound drawn per flight (default 3 6 m/s^2)")
    col.add_argument("--yaw-amplitude", type=float, default=0.4, help="yaw excitation bound [rad] (default 0.4)")
    col.add_argument("--f-max", type=float, default=0.15, help="highest harmonic of the trajectories [Hz] (default 0.15)")
    col.add_argument("--xy-span", type=float, default=20.0, help="horizontal amplitude bound [m] (default 20)")
    col.add_argument("--z-center", type=float, default=6.0, help="centre height of the trajectories [m] (default 6)")
    col.add_argument("--z-amplitude", type=float, default=4.0, help="height amplitude bound [m] (default 4)")
    col.add_argument("--controller", default="geometric", help="who flies the excitation (default geometric, the baseline)")
    col.add_argument("--model", help="model folder for --controller nnmpc (default: the shipped model)")
    col.add_argument("--no-aero", action="store_true", help="fly without the aerodynamic terms")
    col.add_argument("--quiet", action="store_true", help="no progress bars")
    col.set_defaults(func=_cmd_collect)
    tr = sub.add_parser(
        "train",
        help="train a neural ODE model on recorded flights and write a model folder",
        description="Split the flights into train/validation/test by flight, train (makima warm start, window loss of eq. 32), "
        "evaluate on the test flights, and write weights.pt + model.json to --out.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "examples:\n  nnmpc train --data bags/train --out models/mine --window 51 --structure graybox\n"
            "  nnmpc train --data bags/train --out models/l151 --window 151 --max-minutes 14"
        ),
    )
    tr.add_argument("--data", nargs="+", required=True, metavar="BAG_OR_DIR", help="bags, or folders of bags")
    tr.add_argument("--out", required=True, metavar="MODEL_DIR")
    tr.add_argument("--structure", default="graybox", choices=("blackbox", "graybox"), help="model structure (default graybox)")
    tr.add_argument("--hidden", type=int, nargs="+", default=[24, 32, 64, 128, 128, 128, 64, 32, 24], metavar="N",
                    help="hidden layer sizes (default: the paper's 24 32 64 128 128 128 64 32 24)")
    tr.add_argument("--window", type=int, default=51, help="sample length l in ticks (default 51)")
    tr.add_argument("--stride", type=int, default=5, help="ticks between window starts (default 5)")
    tr.add_argument("--substeps", type=int, default=1, help="RK4 steps per tick (default 1)")
    tr.add_argument("--curriculum", type=int, nargs="*", default=[2, 11], metavar="L", help="shorter windows trained first (default 2 11)")
    tr.add_argument("--batch-size", type=int, default=64)
    tr.add_argument("--lr", type=float, default=2e-3, help="Adam learning rate (default 2e-3)")
    tr.add_argument("--weight-decay", type=float, default=1e-7, help="lambda of eq. (32) (default 1e-7)")
    tr.add_argument("--warm-start-steps", type=int, default=3000, help="derivative-matching steps (default 3000)")
    tr.add_argument("--max-epochs", type=int, default=400)
    tr.add_argument("--patience", type=int, default=30, help="epochs without validation improvement before stopping")
    tr.add_argument("--max-minutes", type=float, default=12.0, help="time budget (default 12)")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--split-seed", type=int, default=0, help="seed of the split by flight")
    tr.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    tr.add_argument("--init", metavar="MODEL_DIR",
                    help="fine-tune: start from this model's weights and normalisation (no warm start; use with --curriculum and no lengths to train only the final window)")
    tr.add_argument("--quiet", action="store_true")
    tr.set_defaults(func=_cmd_train)
    ev = sub.add_parser(
        "eval-model",
        help="open-loop prediction errors of a model against the nominal and true models",
        description="Predict open loop from every recorded state under the recorded inputs; errors at 0.5, 1, 2, 3 s "
        "per state group; writes eval.json and figures.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  nnmpc eval-model --data bags/test --out out/eval            # the shipped model\n"
        "  nnmpc eval-model --model models/mine --data bags/train/excite_0005.mcap --out out/eval",
    )
    ev.add_argument("--model", default=None, metavar="MODEL_DIR", help="model folder (default: the shipped model)")
    ev.add_argument("--data", nargs="+", required=True, metavar="BAG_OR_DIR")
    ev.add_argument("--out", required=True, metavar="DIR")
    ev.add_argument("--stride", type=int, default=1, help="ticks between start states (default 1: every state)")
    ev.add_argument("--store", action="store_true", help="also store the metrics in the model's model.json")
    ev.set_defaults(func=_cmd_eval_model)
    bench = sub.add_parser(
        "bench",
        help="measure speed (p50/p99): the parts and the graph, or every controller with its tracking",
        description=(
            "nnmpc bench: dynamics call, simulator tick, baseline tick and a lockstep graph flight.\n"
            "nnmpc bench controllers: every controller's compute time on one state sequence (single-threaded,\n"
            "ratios to nnmpc) and its tracking RMSE on rd1, rd2, rd3 with aerodynamics on; checks the targets."
        ),
        epilog=(
            "examples:\n  nnmpc bench\n  nnmpc bench --quick --out out/bench.json\n"
            "  nnmpc bench controllers --out bags/bench_controllers.json\n"
            "  nnmpc bench controllers --controllers nnmpc,mpc-oracle --trajectories rd1 --duration 20"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    bench.add_argument("what", nargs="?", default="parts", choices=("parts", "controllers"), help="what to measure (default parts)")
    bench.add_argument("--controllers", default="nnmpc,mpc-oracle,nmpc-node,nmpc-nominal,geometric", help="controllers: comma-separated names")
    bench.add_argument("--trajectories", default="rd1,rd2,rd3", help="controllers: comma-separated trajectories")
    bench.add_argument("--duration", type=float, default=30.0, help="controllers: seconds per flight (default 30)")
    bench.add_argument("--model", help="controllers: model folder for nnmpc / nmpc-node (default: shipped)")
    bench.add_argument("--quick", action="store_true", help="fewer repetitions (controllers: 10 s flights, 60 ticks)")
    bench.add_argument("--out", help="also write the figures as JSON here")
    bench.set_defaults(func=_cmd_bench)
    exp = sub.add_parser(
        "experiment",
        help="rerun the paper's experiments (Cases 1-3, Table 3, robustness, ablations) and write a results folder",
        description=(
            "nnmpc experiment paper: every experiment of the paper's section 4.3 from the shipped models, in process and seeded:\n"
            "the tracking matrix of every controller on R_d1-R_d3 (Case 1, Case 3 and Figure 19, Table 3's computing time),\n"
            "Case 2's sample lengths, a robustness sweep over the disturbance std and seeds, and the ablations\n"
            "(linearisation point, black-box vs gray-box, horizon). Writes results.json, results.md (the paper's numbers\n"
            "beside ours) and the figures. About 35 min on 2 cores; --quick is the CI-sized run (about 3 min)."
        ),
        epilog=(
            "examples:\n  nnmpc experiment paper --out bags/paper\n  nnmpc experiment paper --out /tmp/paper --quick\n"
            "  nnmpc experiment paper --out bags/paper --readme README.md     # also regenerate the README's Results block\n"
            "  nnmpc experiment paper --out bags/paper_retrained --retrain --data bags/train --train-minutes 12"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    exp.add_argument("what", choices=("paper",), help="which experiments (paper: the paper's section 4.3)")
    exp.add_argument("--out", required=True, metavar="DIR", help="results folder")
    exp.add_argument("--quick", action="store_true", help="CI-sized: 12 s flights, 2 disturbance levels x 2 seeds, 2 horizons")
    exp.add_argument("--seed", type=int, default=0, help="base seed of the disturbance draws (default 0)")
    exp.add_argument("--model", metavar="MODEL_DIR", help="the NNMPC's model (default: the shipped one)")
    exp.add_argument("--retrain", action="store_true",
                     help="retrain the Case-2 and ablation models (graybox-l51, graybox-l151, blackbox-l51) from --data first")
    exp.add_argument("--data", nargs="+", default=["bags/train"], metavar="BAG_OR_DIR", help="--retrain: the flights (default bags/train)")
    exp.add_argument("--train-minutes", type=float, default=12.0, help="--retrain: budget per model (default 12)")
    exp.add_argument("--readme", metavar="README", help="also replace this README's generated Results block (figures to docs/results/)")
    exp.add_argument("--quiet", action="store_true", help="no progress bar")
    exp.set_defaults(func=_cmd_experiment)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
