"""``nnmpc fly``: start recorder, traj_gen, controller and sim as processes, fly, stop cleanly.

With ``--compose`` (:attr:`FlightSpec.compose`) the four nodes share one process instead
(:mod:`nnmpc_controller.nodes.composed`, which ends itself with the flight); the rest is the same.

The nodes are found through the ament index like ``ros2 run`` does. The sim
holds tick 0 until the graph is connected (its ``start_when_subscribed``
gate), ends the flight itself after ``duration`` simulated seconds, and then
the launcher stops the other nodes with SIGINT, recorder last so the bag is
finalised. If any node dies early, the others are stopped, the bag is
finalised and the launcher exits non-zero naming the node.
"""

from __future__ import annotations

import ctypes
import inspect
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml

from nnmpc_controller.controllers import CONTROLLER_SETTINGS, CONTROLLERS, DEFAULT_CONTROLLER
from nnmpc_controller.errors import FlightError, FlightSpecError, GraphConflictError, LookupFailure
from nnmpc_controller.tools.params_files import check_param_names
from nnmpc_controller.tools.progress import Progress
from nnmpc_controller.tools.ros2cli_compat.run import find_executable
from quad_common.domains import DomainBusyError, DomainClaim, claim_domain
from quad_common.errors import ConfigError, InvalidParameterError, VehicleError
from quad_common.params import TICK_S, check_rate, reference_steps
from quad_common.ros_support import apply_ros_env_defaults, teardown_hung
from quad_common.vehicle import DEFAULT_VEHICLE, load_vehicle, vehicle_params
from quad_sim.simulator import DEFAULT_PLANT, PLANTS
from traj_gen import Trajectory, make_trajectory
from traj_gen.trajectories import SWEEP_OPTIONS

__all__ = ["MODES", "FlightError", "FlightSpec", "fly"]

_PR_SET_PDEATHSIG = 1

MODES = ("lockstep", "realtime")  # the sim's pacing: wait for each command, or keep the wall clock

NODE_ORDER = ("recorder", "traj_gen", "nnmpc_controller", "quad_sim")
# The nodes whose clock is the simulated one: the controller's watchdogs run on it. The sim publishes
# /clock, traj_gen and the recorder read stamps: each /clock subscription more costs every tick's publish.
SIM_TIME_NODES = ("nnmpc_controller", "viz")
SIM_STATUS_TOPIC = "/quad/sim_status"  # quad_sim.node.STATUS_TOPIC (not imported: that module loads rclpy)
COMPOSED = "composed"  # the process of the four nodes with --compose (its log: composed.log)
VIZ = "viz"  # the live view (--viz): started after the graph, outside the start gate, stopped with the publishers
VIZ_PORT = 8765
# The topics only this flight's graph may publish, and the node that does: a second publisher on one of them
# is another graph (or a hand-run node) on the flight's domain, and the flight stops (FOREIGN_CHECK_S apart).
GRAPH_PUBLISHERS = {
    "/quad/odom": "quad_sim",
    "/clock": "quad_sim",
    SIM_STATUS_TOPIC: "quad_sim",
    "/quad/rotor_cmd": "nnmpc_controller",
    "/nnmpc/diagnostics": "nnmpc_controller",
    "/quad/reference": "traj_gen",
}
FOREIGN_CHECK_S = 0.25
EXECUTABLES = {
    COMPOSED: ("nnmpc_controller", "composed"),
    VIZ: ("nnmpc_controller", "viz"),
    "recorder": ("nnmpc_controller", "recorder"),
    "traj_gen": ("traj_gen", "node"),
    "nnmpc_controller": ("nnmpc_controller", "node"),
    "quad_sim": ("quad_sim", "node"),
}


@dataclass(frozen=True)
class FlightSpec:
    """What to fly. ``params`` holds extra ``node -> {name: value}`` ROS parameters."""

    trajectory: str = "rd1"
    controller: str = DEFAULT_CONTROLLER
    duration: float = 30.0
    mode: str = "lockstep"
    bag: Path = Path("bags/flight.mcap")
    time_scale: float = 1.0
    params: dict[str, dict[str, str]] = field(default_factory=dict)
    model: str | None = None  # the controller's model folder; None: the shipped default
    vehicle: str = DEFAULT_VEHICLE  # a shipped vehicle name or a vehicle file path, for the sim and the controller
    plant: str = DEFAULT_PLANT  # quad_sim's plant: builtin or rotorpy
    rate_hz: float = 1.0 / TICK_S  # the one loop rate of sim, traj_gen, controller (and so the recorder's ticks)
    viz: bool = False  # also start the live view: a Foxglove WebSocket server on 127.0.0.1:viz_port
    viz_port: int = VIZ_PORT
    compose: bool = False  # the four nodes in one process (nodes.composed): the same flight, less CPU

    @property
    def served_port(self) -> int:
        """The live view's port: ``viz_port``, or a ``--param viz:port:=N`` given on top."""
        given = self.params.get(VIZ, {}).get("port")
        try:
            return int(given) if given is not None else self.viz_port
        except ValueError as exc:
            raise FlightSpecError("--param", f"--param viz:port:={given}: not an integer") from exc

    @property
    def nodes(self) -> tuple[str, ...]:
        """The nodes this flight runs, in start order."""
        return NODE_ORDER + ((VIZ,) if self.viz else ())

    @property
    def processes(self) -> tuple[str, ...]:
        """The processes this flight starts, in start order: a node each, or the composed four (and the view)."""
        return ((COMPOSED,) + ((VIZ,) if self.viz else ())) if self.compose else self.nodes

    def validate(self) -> None:
        """Refuse, naming the option, anything that cannot be flown (FlightSpecError: exit status 2)."""
        _trajectory(self)  # raises TrajectoryError, naming the option
        if self.controller not in CONTROLLERS:
            raise FlightSpecError(
                "--controller", f"--controller {self.controller!r}: unknown; known: {', '.join(CONTROLLERS)}"
            )
        if self.model and "model_path" not in CONTROLLER_SETTINGS[self.controller]:
            raise FlightSpecError(
                "--model", f"--model {self.model}: controller {self.controller!r} flies no learned model"
            )
        if self.mode not in MODES:
            raise FlightSpecError("--mode", f"--mode {self.mode!r}: must be {' or '.join(MODES)}")
        if not (self.duration > 0):
            raise FlightSpecError("--duration", f"--duration {self.duration!r}: must be > 0 s")
        unknown = set(self.params) - set(NODE_ORDER) - {VIZ}  # viz's are used with --viz, as a file's for it
        if unknown:
            raise FlightSpecError(
                "--param", f"--param for unknown node(s) {sorted(unknown)}; nodes: {', '.join((*NODE_ORDER, VIZ))}"
            )
        for node, entries in self.params.items():
            check_param_names(node, entries)  # a misspelt name would otherwise fly the default silently
        if self.viz:
            _check_port_free(self.served_port)
        try:
            vehicle_params(self.vehicle)
        except VehicleError as exc:
            raise FlightSpecError("--vehicle", str(exc)) from exc
        if self.plant not in PLANTS:
            raise FlightSpecError("--plant", f"--plant {self.plant!r}: unknown plant; known: {', '.join(PLANTS)}")
        if self.plant == "rotorpy":
            self._check_rotorpy()
        try:
            check_rate(self.rate_hz)
        except InvalidParameterError as exc:
            raise FlightSpecError("--rate-hz", f"--rate-hz {self.rate_hz!r}: {exc.reason}") from exc

    def _check_rotorpy(self) -> None:
        """The vehicle must be one RotorPy can take; one without motor lag only with ``rotorpy.motor_lag:=false``."""
        vehicle = load_vehicle(self.vehicle)
        try:
            vehicle.to_rotorpy_params(motor_model=False)
        except VehicleError as exc:
            raise FlightSpecError("--vehicle", f"--vehicle {self.vehicle}: plant rotorpy cannot fly it: {exc}") from exc
        lag = self.params.get("quad_sim", {}).get("rotorpy.motor_lag", True)
        lag_on = yaml.safe_load(lag) if isinstance(lag, str) else bool(lag)
        if vehicle.motor_time_constant <= 0.0 and lag_on:
            raise FlightSpecError(
                "--vehicle",
                f"--vehicle {self.vehicle}: has no motor time constant, which RotorPy's motor model needs; fly it on "
                "plant rotorpy with --param quad_sim:rotorpy.motor_lag:=false",
            )

    @property
    def metadata(self) -> dict[str, str]:
        """What the recorder writes into the bag's metadata record: what was flown."""
        vehicle = load_vehicle(self.vehicle)
        return {
            "vehicle": self.vehicle,
            "vehicle_name": vehicle.name,
            "vehicle_hash": vehicle.content_hash(),
            "plant": self.plant,
            "rate_hz": repr(float(self.rate_hz)),
            "controller": self.controller,
            "trajectory": self.trajectory,
        }


def _check_port_free(port: int) -> None:
    """FlightSpecError unless 127.0.0.1:``port`` can be listened on (the viz node itself exits 2 on a race)."""
    import socket

    if not 1 <= port <= 65535:
        raise FlightSpecError("--viz-port", f"--viz-port {port}: must be 1 to 65535")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        # as the server does: a port whose last connections linger in TIME_WAIT is free, a listened one is not
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(("127.0.0.1", port))
        except OSError as exc:
            raise FlightSpecError(
                "--viz-port",
                f"--viz-port {port}: 127.0.0.1:{port} is in use ({exc.strerror}); is another bridge or viewer "
                "server running? choose another port with --viz-port N",
            ) from exc


# traj_gen parameters that shape the trajectory (make_trajectory's options): the start state, 1 m below the
# first point, must see them. The speed-sweep ones read 0 as "the default", as the traj_gen node does.
_SHAPE_OPTIONS = frozenset(inspect.signature(make_trajectory).parameters) - {"name", "time_scale"}
_SWEEP_ZERO_IS_DEFAULT = frozenset().union(*SWEEP_OPTIONS.values())


def _trajectory(spec: FlightSpec) -> Trajectory:
    """The trajectory traj_gen will fly: the name, --time-scale and the shape options among its --param values."""
    options: dict[str, Any] = {}
    for name, text in spec.params.get("traj_gen", {}).items():
        if name not in _SHAPE_OPTIONS:
            continue
        # --param values are text in the -p name:=value syntax (YAML, as rclpy reads it); callers such as
        # collect pass numbers and lists directly.
        value = yaml.safe_load(text) if isinstance(text, str) else text
        if isinstance(value, list):
            value = tuple(value)
        if name in _SWEEP_ZERO_IS_DEFAULT and value == 0:
            continue
        options[name] = value
    try:
        return make_trajectory(spec.trajectory, time_scale=spec.time_scale, **options)
    except TypeError as exc:
        raise FlightSpecError("--param", f"--param traj_gen: {exc}") from exc


def _fmt(value: object, *, quote: bool = False) -> str:
    """A value as a ``-p name:=value`` override (YAML); strings in lists are quoted."""
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_fmt(v, quote=True) for v in value) + "]"
    if isinstance(value, str) and quote:
        return "'" + value.replace("'", "''") + "'"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _node_params(spec: FlightSpec) -> dict[str, dict[str, object]]:
    start = _trajectory(spec).start_state()
    # Tick 0 waits until every node that must see it, the recorder above all, subscribes.
    gate = [
        f"{topic}@recorder"
        for topic in (
            "/clock",
            "/quad/odom",
            "/quad/reference",
            "/quad/rotor_cmd",
            "/nnmpc/diagnostics",
            "/quad/sim_status",
        )
    ]
    gate += ["/clock@traj_gen", "/quad/odom@nnmpc_controller", "/quad/reference@nnmpc_controller"]
    gate += [f"{SIM_STATUS_TOPIC}@nnmpc_fly"]
    tick = 1.0 / float(spec.rate_hz)
    base: dict[str, dict[str, object]] = {
        "recorder": {
            "bag_path": str(spec.bag),
            "vehicle": spec.vehicle,
            "metadata": [f"{k}={v}" for k, v in spec.metadata.items()],
        },
        "traj_gen": {
            "trajectory": spec.trajectory,
            "time_scale": float(spec.time_scale),
            "dt": tick,
            "horizon": reference_steps(tick),
        },
        "nnmpc_controller": {
            "controller": spec.controller,
            "vehicle": spec.vehicle,
            "plant": spec.plant,
            "dt": tick,
            # the recorder on every output, before the first command (its match can come after the sim's gate)
            "first_command_waits_for": [
                f"{topic}@recorder" for topic in ("/quad/rotor_cmd", "/nnmpc/diagnostics", "/nnmpc/predicted_path")
            ],
            **({"model_path": str(spec.model)} if spec.model else {}),
        },
        "quad_sim": {
            "vehicle": spec.vehicle,
            "plant": spec.plant,
            "rate_hz": float(spec.rate_hz),
            "mode": spec.mode,
            "duration_s": float(spec.duration),
            "initial_state": [float(v) for v in start],
            "start_when_subscribed": gate,
        },
        VIZ: {"port": int(spec.viz_port), "vehicle": spec.vehicle},
    }
    for node, extra in spec.params.items():
        base[node].update(extra)
    return base


class _StatusFollower:
    """Follows the sim's status (``/quad/sim_status``, each simulated second and at the end) from inside
    the launcher, to know how far the flight is and draw its progress bar.

    Not /clock: one message per tick woke the launcher up every tick, a quarter of a core of the 2-core
    machine spent on a progress bar.
    """

    def __init__(self, duration: float, enabled: bool, domain: int) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node

        from quad_common.ros_support import graph_qos

        rclpy.init(args=[], domain_id=domain, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self._rclpy = rclpy
        self.domain = domain
        self.node = Node("nnmpc_fly")
        self._next_check = 0.0
        self.sim_time = 0.0  # simulated seconds flown
        self.duration = duration
        self.bar = Progress(duration, enabled=enabled)
        self._last_draw = -1.0
        self.node.create_subscription(DiagnosticArray, SIM_STATUS_TOPIC, self._on_status, graph_qos())

    def _on_status(self, msg: Any) -> None:
        values = {kv.key: kv.value for status in msg.status for kv in status.values}
        try:
            self.sim_time = float(values["ticks"]) / float(values["rate_hz"])  # the time flown
        except (KeyError, ValueError, ZeroDivisionError):  # not the sim's status: keep the last
            pass

    def poll(self, wall_elapsed: float) -> None:
        """Spin once; redraw when the sim has said how far it is. Raises FlightError when another graph's
        publisher is on this one's topics (checked every FOREIGN_CHECK_S)."""
        self._rclpy.spin_once(self.node, timeout_sec=0.02)  # also how soon the end of the flight is seen
        if wall_elapsed >= self._next_check:
            self._next_check = wall_elapsed + FOREIGN_CHECK_S
            foreign = self.foreign_publishers()
            if foreign:
                raise GraphConflictError(
                    f"another graph is on this flight's ROS_DOMAIN_ID={self.domain}: {'; '.join(foreign)}. "
                    "The flight was stopped, since its messages would mix with the other's. Unset ROS_DOMAIN_ID "
                    "(each flight then takes a free domain of its own) or stop the other graph"
                )
        if self.sim_time != self._last_draw:
            self._last_draw = self.sim_time
            rtf = self.sim_time / wall_elapsed if wall_elapsed > 0 else 0.0
            self.bar.update(self.sim_time, f"{self.sim_time:6.1f}/{self.duration:.1f} s sim  x{rtf:5.1f} real time")

    def foreign_publishers(self) -> list[str]:
        """Each graph topic with more publishers than its one (:data:`GRAPH_PUBLISHERS`), and theirs."""
        found = []
        for topic, owner in GRAPH_PUBLISHERS.items():
            infos = self.node.get_publishers_info_by_topic(topic)
            if len(infos) > 1:
                nodes = ", ".join(sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos))
                found.append(f"{topic} has {len(infos)} publishers ({nodes}), this flight's {owner} being one")
        return found

    def close(self) -> None:
        self.bar.close()
        self.node.destroy_node()
        self._rclpy.try_shutdown()


@dataclass(frozen=True)
class FlightResult:
    bag: Path
    wall_seconds: float
    sim_seconds: float
    exit_codes: dict[str, int]


def fly(spec: FlightSpec, *, progress: bool = True, log_dir: Path | None = None) -> FlightResult:
    """Run one flight. Raises FlightError naming the node that failed."""
    spec.validate()
    apply_ros_env_defaults()
    spec.bag.parent.mkdir(parents=True, exist_ok=True)
    if spec.bag.exists():
        spec.bag.unlink()
    log_dir = log_dir or spec.bag.with_suffix(".logs")
    log_dir.mkdir(parents=True, exist_ok=True)
    params = _node_params(spec)
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs = {}
    tracker: _StatusFollower | None = None
    wall_start = time.monotonic()
    failure: str | None = None
    viz_warned = False
    claim = _claim_domain(spec, progress)
    env = {**os.environ, "ROS_DOMAIN_ID": str(claim.domain)}
    previous = {sig: signal.signal(sig, _raise_keyboard_interrupt) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        # Nodes first, then the launcher's own DDS participant: fork before any DDS thread exists.
        for name in spec.processes:
            logs[name] = (log_dir / f"{name}.log").open("w")
            procs[name] = _start_process(name, params, logs[name], env)
        tracker = _StatusFollower(spec.duration, progress, claim.domain)
        ender = COMPOSED if spec.compose else "quad_sim"  # whose exit is the end of the flight
        while True:
            tracker.poll(time.monotonic() - wall_start)
            sim_rc = procs[ender].poll()
            dead = [n for n, p in procs.items() if n not in (ender, VIZ) and p.poll() is not None]
            if VIZ in procs and procs[VIZ].poll() is not None and not viz_warned:
                viz_warned = True  # the live view is best effort: the flight goes on without it
                print(
                    f"nnmpc fly: warning: the live view exited with status {procs[VIZ].returncode} "
                    f"(log {log_dir / (VIZ + '.log')}); flying on without it",
                    file=sys.stderr,
                )
            if dead:
                failure = f"{_what(dead[0])} exited early with status {procs[dead[0]].returncode}"
                break
            if sim_rc is not None:
                if sim_rc != 0:
                    failure = f"{_what(ender)} exited with status {sim_rc}"
                break
        # Let the last command and diagnostics reach the recorder before their publishers stop (the
        # recorder then drains what is still on its way before it closes the bag). The composed process
        # has done that itself by the time it ends.
        drain = time.monotonic() + (0.0 if spec.compose else 0.1)
        while time.monotonic() < drain:
            tracker.poll(time.monotonic() - wall_start)
    except GraphConflictError as exc:  # another graph on the domain: stop, and say why with the nodes' logs
        failure = str(exc)
    finally:
        codes = _stop_all(procs)
        claim.release()
        if tracker is not None:
            tracker.close()
        for f in logs.values():
            f.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    wall = time.monotonic() - wall_start
    _forgive_hung_teardowns(codes, log_dir)
    bad = {n: c for n, c in codes.items() if c != 0 and n != VIZ}  # the live view is best effort
    if failure is None and bad:
        name, code = next(iter(bad.items()))
        failure = f"{_what(name)} exited with status {code} when stopped"
    # A failure is always set once a node exited badly; the composed process finishes its bag itself
    # unless a signal killed it or the recorder's close failed.
    if ("recorder" in bad or (COMPOSED in bad and not _bag_finished(spec.bag))) and failure is not None:
        failure += "; " + _finalise_unfinished_bag(spec.bag)
    if failure is not None:
        tails = []
        for name in bad or {n: 0 for n in procs}:
            text = (log_dir / f"{name}.log").read_text(errors="replace").strip().splitlines()[-5:]
            tails.append(f"--- {name} (log {log_dir / (name + '.log')}):\n" + "\n".join(text))
        raise FlightError(failure + "\n" + "\n".join(tails))
    return FlightResult(spec.bag, wall, tracker.sim_time if tracker else 0.0, codes)


def _forgive_hung_teardowns(codes: dict[str, int], log_dir: Path) -> None:
    """Status 0 (and a warning) for each node whose teardown backstop ended it (:func:`_teardown_hung`)."""
    for name in [n for n, c in codes.items() if c == 1 and n != COMPOSED and _teardown_hung(log_dir, n)]:
        print(
            f"nnmpc fly: [WARN] {_what(name)}: rclpy's teardown hung after the node had closed, and its backstop "
            f"ended it (its work was done; the tracebacks are in {log_dir / (name + '.log')})",
            file=sys.stderr,
        )
        codes[name] = 0


def _teardown_hung(log_dir: Path, name: str) -> bool:
    """Whether node ``name``'s process was ended by its teardown backstop (quad_common.ros_support: armed
    only once the node has closed, so its work was done) and had reported no error before, by its log."""
    try:
        text = (log_dir / f"{name}.log").read_text(errors="replace")
    except OSError:
        return False
    return teardown_hung(text) and "[ERROR]" not in text


def _what(process: str) -> str:
    """A process's name in messages: the node it runs, or the composed nodes."""
    return f"the composed nodes' process ({', '.join(NODE_ORDER)})" if process == COMPOSED else f"node '{process}'"


def _ros_args(name: str, params: dict[str, object]) -> list[str]:
    """Node ``name``'s command-line arguments: ``--ros-args`` and a ``-p`` per parameter."""
    args = ["--ros-args"] + (["-p", "use_sim_time:=true"] if name in SIM_TIME_NODES else [])
    for key, value in params.items():
        args += ["-p", f"{key}:={_fmt(value)}"]
    return args


def _start_process(
    name: str, params: dict[str, dict[str, object]], log: IO[str], env: dict[str, str]
) -> subprocess.Popen[bytes]:
    """Start process ``name`` (a node, or the composed four, each with its ``params``), its output to ``log``,
    in its own session, on ``env``'s domain."""
    try:
        exe = find_executable(*EXECUTABLES[name])
    except LookupFailure as exc:
        raise FlightError(f"{_what(name)}: {exc} (is the package installed? run `make setup`)") from exc
    if name == COMPOSED:
        args = [exe] + [a for node in NODE_ORDER for a in ("--node", node, *_ros_args(node, params[node]))]
    else:
        args = [exe, *_ros_args(name, params[name])]
    return subprocess.Popen(
        args, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True, preexec_fn=_die_with_parent
    )


def _claim_domain(spec: FlightSpec, progress: bool) -> DomainClaim:
    """This flight's DDS domain (quad_common.domains): the user's ROS_DOMAIN_ID, or a free one of the pool."""
    try:
        claim = claim_domain(holder=f"nnmpc fly -> {spec.bag}")
    except ConfigError as exc:
        raise FlightSpecError("ROS_DOMAIN_ID", str(exc)) from exc
    except DomainBusyError as exc:
        raise FlightError(str(exc)) from exc
    if progress and not claim.user_set and claim.domain != 0:
        print(
            f"nnmpc fly: this graph is on ROS_DOMAIN_ID={claim.domain}, the first domain no other flight holds "
            f"(export ROS_DOMAIN_ID={claim.domain} to watch it with ros2 topic)",
            file=sys.stderr,
        )
    return claim


def _bag_finished(bag: Path) -> bool:
    """Whether ``bag`` ends as a finished MCAP file does: with the magic bytes after its footer."""
    try:
        with bag.open("rb") as f:
            f.seek(-len(_MCAP_MAGIC), os.SEEK_END)
            return f.read() == _MCAP_MAGIC
    except OSError:  # missing, or shorter than the magic
        return False


_MCAP_MAGIC = b"\x89MCAP0\r\n"


def _finalise_unfinished_bag(bag: Path) -> str:
    """The recorder died, so nobody finished its file: rewrite what is readable as a finished MCAP."""
    from nnmpc_controller.bags.reader import BagReadError, recover_bag

    if not bag.exists():
        return f"no bag was written ({bag})"
    tmp = bag.with_name(bag.name + ".recovering")
    try:
        counts = recover_bag(bag, tmp)
    except BagReadError as exc:
        return f"the bag could not be recovered ({exc}); left as it was"
    os.replace(tmp, bag)
    return f"bag {bag} finalised from its last complete chunk ({sum(counts.values())} messages)"


def _raise_keyboard_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def _die_with_parent() -> None:
    """In the child, before exec: SIGINT when the launcher dies, so no node outlives it (Linux).

    SIGINT and SIGTERM are also unblocked and get their default action back: a blocked or ignored signal
    stays so across exec, and a launcher inside a Ray worker (whose main thread blocks SIGINT) would
    otherwise start nodes that nothing but SIGKILL stops, leaving the bag unfinished.
    """
    stop_signals = (signal.SIGINT, signal.SIGTERM)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, stop_signals)
    for sig in stop_signals:
        signal.signal(sig, signal.SIG_DFL)
    try:
        ctypes.CDLL(None).prctl(_PR_SET_PDEATHSIG, signal.SIGINT)
    except (OSError, AttributeError):
        pass  # not Linux: the launcher's own handlers still stop the nodes


def _stop_all(procs: dict[str, subprocess.Popen[bytes]], timeout: float = 10.0) -> dict[str, int]:
    """SIGINT every node still running (the recorder last), escalate to SIGKILL; return exit codes.

    Further SIGINT/SIGTERM to the launcher are ignored meanwhile: a second
    Ctrl-C must not leave the recorder running with an unfinished bag.
    """
    previous = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGTERM)}
    codes: dict[str, int] = {}
    try:
        # Every publisher first, all at once; the recorder last, once nothing new can come.
        for group in ([n for n in (*NODE_ORDER, VIZ, COMPOSED) if n != "recorder"], ["recorder"]):
            running = [procs[n] for n in group if n in procs and procs[n].poll() is None]
            for proc in running:
                proc.send_signal(signal.SIGINT)
            deadline = time.monotonic() + timeout
            for proc in running:
                try:
                    proc.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
        codes = {name: proc.returncode for name, proc in procs.items()}
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return codes
