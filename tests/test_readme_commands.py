"""Every command the README shows a newcomer runs here, shortened where the full run is long (issue 20).

The list is derived from the README itself: every line of every ``bash`` block in the
top block, the Quickstart (with its node and colcon parts) and "Any vehicle, any plant,
any rate". Each command must have an entry in ``COMMANDS`` and each entry must be in the
README, so the two cannot drift apart. An entry says how the command is shortened and
what it promises (exit status, the files it writes, what it prints); the commands run in
a scratch folder standing in for the repository root (``bags/``, ``models/``, ``out/``
there), in groups that run three at a time, each group on a ROS domain of its own.

Some commands are run by another test with the same options, and only checked for it here
(``Elsewhere``: the test's source must pass those options): the paper experiments'
``--quick`` run, the soak at a minute's scale, collect/train/eval-model, colcon, the
RotorPy graph flight and its report, the controller bench on a subset. ``make test`` and
``make lint`` are this run and its first step. Docker is not run (no engine here).
"""

from __future__ import annotations

import ast
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from nnmpc_controller.bags.reader import read_flight, read_metadata

pytestmark = pytest.mark.graph  # flights through the ROS 2 graph; `make test-fast` leaves them out

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
SECTIONS = ("# nnmpc", "## Quickstart", "### colcon", "### Docker", "## Any vehicle, any plant, any rate")
FLY_S = "2"  # seconds of a shortened 10 Hz flight
FLY_100HZ_S = "0.3"  # and of a 100 Hz one (the graph costs about 0.1 s of wall time per tick there)
BENCH_S = "5.2"  # bench flights (their RMSE is taken after the first 5 s)


# ---------------------------------------------------------------- the README's commands


def _key(line: str) -> str:
    """A command as the shell reads it (comments, continuations and spacing removed)."""
    return shlex.join(shlex.split(line, comments=True))


def readme_commands(text: str) -> list[str]:
    """Every command in the bash blocks of the README's SECTIONS, in order."""
    out: list[str] = []
    section, block, pending = "", False, ""
    for line in text.splitlines():
        if line.startswith("#") and not block:
            section = line
        if line.strip().startswith("```"):
            block = not block and line.strip() == "```bash"
            continue
        if not block or not section.startswith(SECTIONS):
            continue
        pending += line.rstrip().removesuffix("\\") + " "
        if not line.rstrip().endswith("\\"):
            if pending.strip() and (key := _key(pending)):
                out.append(key)
            pending = ""
    return out


# ---------------------------------------------------------------- how each one runs


@dataclass
class Ran:
    """One shortened command as it ran."""

    argv: list[str]
    returncode: int
    output: str
    seconds: float


@dataclass
class Sandbox:
    """The scratch repository root, and what ran there."""

    root: Path
    domain: int
    ran: dict[str, Ran] = field(default_factory=dict)

    def env(self) -> dict[str, str]:
        return {
            **os.environ,
            "ROS_DOMAIN_ID": str(self.domain),
            "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}",
        }

    def run(self, key: str, argv: list[str], *, timeout: float = 300) -> Ran:
        start = time.monotonic()
        proc = subprocess.run(
            argv, cwd=self.root, env=self.env(), capture_output=True, text=True, timeout=timeout, check=False
        )
        ran = Ran(argv, proc.returncode, proc.stdout + proc.stderr, time.monotonic() - start)
        self.ran[key] = ran
        default_bag = self.root / "bags" / "flight.mcap"
        if "fly" in argv and "--bag" not in argv and default_bag.exists():  # the next flight would overwrite it
            default_bag.rename(ran_bag(self, key))
        return ran


def _set(argv: list[str], option: str, *values: str) -> list[str]:
    """argv with ``option`` taking ``values`` (replaced where present, appended where not)."""
    out = list(argv)
    if option in out:
        i = out.index(option)
        j = i + 1
        while j < len(out) and not out[j].startswith("--"):
            j += 1
        out[i + 1 : j] = list(values)
    else:
        out += [option, *values]
    return out


def _venv(argv: list[str]) -> list[str]:
    """The venv's tools by absolute path; a bare ``ros2`` is the venv's (as after ``source .venv/bin/activate``)."""
    argv = [str(BIN / a.removeprefix(".venv/bin/")) if a.startswith(".venv/bin/") else a for a in argv]
    return [str(BIN / "ros2"), *argv[1:]] if argv[:1] == ["ros2"] else argv


def shortened(key: str) -> list[str]:
    """The README command, runnable here and short: the venv's tools, flights of seconds."""
    argv = _venv(shlex.split(key))
    if argv[1:3] == ["fly", "--help"]:
        return argv
    if argv[1] == "fly":
        return _set(argv, "--duration", FLY_100HZ_S if "--rate-hz" in argv else FLY_S)
    if argv[1:3] == ["bench", "controllers"] and "--speeds" in argv:  # nmpc-nominal flies in the graph flights
        return _set(_set(_set(argv, "--speeds", "2"), "--duration", BENCH_S), "--controllers", "rotorpy-se3,geometric")
    if argv[1:3] == ["bench", "controllers"]:
        return _set(argv, "--duration", BENCH_S)
    return argv


def make_recipe(target: str) -> list[str]:
    """The commands ``make TARGET`` runs after setup, as make prints them."""
    # Under `make test` this is a sub-make: without --no-print-directory it prints "make[1]: Entering ...".
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    proc = subprocess.run(
        ["make", "-n", "--no-print-directory", "-o", "setup", target],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    lines = [line for line in proc.stdout.splitlines() if line.strip()]
    assert lines and not any(line.startswith("make") for line in lines), proc.stdout
    return lines


def run_make(box: Sandbox, key: str, target: str, extra: Callable[[list[str]], list[str]]) -> Ran:
    """``make TARGET``'s recipe in the sandbox, each step shortened by ``extra``; one Ran for all."""
    steps, output, status, seconds = [], "", 0, 0.0
    for line in make_recipe(target):
        step = box.run(f"{key} :: {line}", extra(_venv(shlex.split(line))))
        steps.append(step.argv)
        output += step.output
        status = status or step.returncode
        seconds += step.seconds
    ran = Ran([a for s in steps for a in s], status, output, seconds)
    box.ran[key] = ran
    return ran


# ---------------------------------------------------------------- the groups


def _demo_chain(box: Sandbox) -> None:
    """make demo -> report, replay, recover (a truncated copy), rd2, and two bags side by side."""

    def shorter_demo(argv: list[str]) -> list[str]:
        return _set(argv, "--duration", FLY_S) if "fly" in argv else argv

    run_make(box, "make demo", "demo", shorter_demo)
    bags = box.root / "bags"
    shutil.copy(bags / "demo.mcap", bags / "rd1.mcap")
    data = (bags / "demo.mcap").read_bytes()
    (bags / "crashed.mcap").write_bytes(data[: len(data) * 2 // 3])  # a recorder killed mid-file
    for key in GROUPS["demo"][1:]:
        step = f"make demo :: {key}"
        if step in box.ran:  # the recipe's own report step is this command: its run counts
            box.ran[key] = box.ran[step]
        else:
            box.run(key, shortened(key))


def _learning_chain(box: Sandbox) -> None:
    """Fly "your model": collect, train and eval-model are test_model_pipeline's; models/mine is the shipped one."""
    shutil.copytree(REPO / "src/nnmpc_controller/nnmpc_controller/models/default", box.root / "models" / "mine")
    for key in GROUPS["learning"]:
        box.run(key, shortened(key))


def _vehicle_flights(box: Sandbox) -> None:
    """Your own vehicle file first (a copy of the Hummingbird's at path/to/my_quad.yaml), then the rest."""
    target = box.root / "path" / "to" / "my_quad.yaml"
    target.parent.mkdir(parents=True)
    shutil.copy(REPO / "src/quad_common/quad_common/vehicles/hummingbird.yaml", target)
    for key in GROUPS["vehicles"]:
        box.run(key, shortened(key))


def _plain(group: str) -> Callable[[Sandbox], None]:
    def run(box: Sandbox) -> None:
        for key in GROUPS[group]:
            if key == "make bench":
                run_make(box, key, "bench", _shorter_bench)
            else:
                box.run(key, shortened(key))

    return run


def _shorter_bench(argv: list[str]) -> list[str]:
    if "controllers" in argv:  # the other controllers' rows are test_bench_controllers'
        argv = _set(_set(argv, "--trajectories", "rd1"), "--duration", BENCH_S)
        return [*_set(argv, "--controllers", "nnmpc"), "--quick"]
    return [*argv, "--quick"]


def _nodes(box: Sandbox) -> None:
    """The README's node block: the nodes started by ``ros2 run`` as a user types them, stopped by Ctrl-C."""
    env = box.env()
    starts = [k for k in GROUPS["nodes"] if k.startswith("ros2 run") and "--help" not in k and "geometric" not in k]
    procs, logs = {}, {}
    for i, key in enumerate(starts):
        argv = shlex.split(key)
        logs[key] = box.root / f"node{i}.log"
        with logs[key].open("w") as log:
            procs[key] = subprocess.Popen(
                [str(BIN / "ros2"), *argv[1:]],
                cwd=box.root,
                env={**env, "PYTHONUNBUFFERED": "1"},
                stdout=log,
                stderr=log,
            )
    recorder_log = next(logs[k] for k in starts if "recorder" in k)
    viz_log = next(logs[k] for k in starts if " viz " in k)
    deadline = time.monotonic() + 90
    try:
        while time.monotonic() < deadline and "/quad/rotor_cmd" not in recorder_log.read_text():
            time.sleep(0.1)  # until the recorder has seen the controller's commands (torch loads first)
        while time.monotonic() < deadline and "Foxglove WebSocket server" not in viz_log.read_text():
            time.sleep(0.1)  # and the live view serves
        time.sleep(2.0)  # a few realtime seconds of flight, and a live change of a weight
        for key in GROUPS["nodes"]:
            if key.startswith("ros2 param"):
                box.run(key, [str(BIN / "ros2"), *shlex.split(key)[1:]], timeout=60)
        time.sleep(2.0)
    finally:
        for proc in procs.values():
            proc.send_signal(signal.SIGINT)
        for key, proc in procs.items():
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            box.ran[key] = Ran(list(map(str, proc.args)), proc.returncode, logs[key].read_text(), 0.0)
    venv = shlex.quote(str(BIN.parent / "bin" / "activate"))
    box.run("source .venv/bin/activate", ["bash", "-c", f"source {venv} && command -v ros2 nnmpc"])
    for key in GROUPS["nodes"]:
        if key not in box.ran and key.startswith(("ros2 run", "ros2 pkg")):
            argv = [str(BIN / "ros2"), *shlex.split(key)[1:]]
            if "geometric" in key:  # a controller on its own: it starts, waits for odometry, and stops on Ctrl-C
                box.ran[key] = _start_and_interrupt(box, argv, node="nnmpc_controller")
            else:
                box.run(key, argv)


def _start_and_interrupt(box: Sandbox, argv: list[str], *, node: str) -> Ran:
    """Start a node, wait until it is on the graph, then Ctrl-C it."""
    start = time.monotonic()
    proc = subprocess.Popen(
        argv, cwd=box.root, env=box.env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        assert _wait_for_node(box.domain, node, timeout=90), f"{node} never joined the graph"
        time.sleep(0.5)
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    return Ran(argv, proc.returncode, out, time.monotonic() - start)


def _wait_for_node(domain: int, name: str, timeout: float) -> bool:
    """Whether a node called ``name`` joins the graph of ``domain`` within ``timeout`` s (our own rclpy context)."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=domain)
    watcher = rclpy.create_node("readme_watch", context=context)
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if name in watcher.get_node_names():
                return True
            time.sleep(0.1)
        return False
    finally:
        watcher.destroy_node()
        rclpy.shutdown(context=context)


GROUPS: dict[str, list[str]] = {
    "demo": [
        "make demo",
        ".venv/bin/nnmpc report bags/demo.mcap --out bags/demo_report",
        ".venv/bin/nnmpc replay bags/demo.mcap --rate 2 --clock",
        ".venv/bin/nnmpc recover bags/crashed.mcap --out bags/crashed.fixed.mcap",
        ".venv/bin/nnmpc fly --trajectory rd2 --duration 20 --bag bags/rd2.mcap",
        ".venv/bin/nnmpc report bags/rd1.mcap bags/rd2.mcap --out out/compare",
        ".venv/bin/nnmpc bag info bags/demo.mcap --json",
        "ros2 bag info bags/demo.mcap",
        "ros2 interface show nav_msgs/msg/Odometry",
    ],
    "learning": [
        ".venv/bin/nnmpc fly --model models/mine --param nnmpc_controller:mpc.horizon:=30",
    ],
    "flights": [
        ".venv/bin/nnmpc fly --help",
        ".venv/bin/nnmpc fly --trajectory rd3 --time-scale 0.75 --mode realtime --duration 20",
        ".venv/bin/nnmpc fly --param quad_sim:A_k:=0.0",
        ".venv/bin/nnmpc fly --controller mpc-oracle --trajectory rd2",
        ".venv/bin/nnmpc fly --controller geometric --trajectory circle --param traj_gen:speed:=2.0 --duration 20",
        ".venv/bin/nnmpc fly --plant rotorpy --vehicle hummingbird --rate-hz 100 --trajectory circle"
        " --param traj_gen:speed:=6.0 --duration 12",
    ],
    "vehicles": [
        ".venv/bin/nnmpc fly --vehicle path/to/my_quad.yaml --rate-hz 50 --controller geometric",
        ".venv/bin/nnmpc fly --plant rotorpy --vehicle hummingbird --rate-hz 100 --controller geometric --trajectory circle",
        ".venv/bin/nnmpc fly --plant rotorpy --vehicle hummingbird --rate-hz 100 --controller nmpc-nominal --trajectory circle",
        ".venv/bin/nnmpc fly --plant rotorpy --vehicle hummingbird --rate-hz 100 --controller geometric --trajectory circle"
        " --param quad_sim:rotorpy.wind:=dryden --param quad_sim:seed:=3",
        ".venv/bin/nnmpc bench controllers --vehicle hummingbird --plant rotorpy --rate-hz 100 --speeds 2 4 8",
    ],
    "bench": ["make bench"],
    "nodes": [
        "ros2 run quad_sim node --ros-args -p mode:=realtime",
        "ros2 run traj_gen node --ros-args -p trajectory:=rd1",
        "ros2 run nnmpc_controller node --ros-args -p use_sim_time:=true",
        "ros2 run nnmpc_controller recorder --ros-args -p bag_path:=bags/manual.mcap",
        "ros2 run nnmpc_controller viz --ros-args -p use_sim_time:=true -p port:=8765",
        "ros2 run nnmpc_controller node --help",
        "ros2 run nnmpc_controller node --ros-args -p use_sim_time:=true -p controller:=geometric -p \"model_path:=''\"",
        "ros2 pkg executables nnmpc_controller",
        "ros2 param set /nnmpc_controller mpc.q_velocity 1.0",
        "source .venv/bin/activate",
    ],
}
RUNNERS: dict[str, Callable[[Sandbox], None]] = {
    "demo": _demo_chain,
    "learning": _learning_chain,
    "flights": _plain("flights"),
    "vehicles": _vehicle_flights,
    "bench": _plain("bench"),
    "nodes": _nodes,
}


# ---------------------------------------------------------------- what each one promises


def _ok(ran: Ran) -> None:
    assert ran.returncode == 0, f"{shlex.join(ran.argv)} exited {ran.returncode}:\n{ran.output[-3000:]}"


def _option(key: str, option: str, default: str) -> str:
    argv = shlex.split(key)
    return argv[argv.index(option) + 1] if option in argv else default


def _rosbags_counts(bag: Path) -> dict[str, int]:
    """Messages per topic (every recorded topic, empty ones too), counted by rosbags (the independent reader)."""
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        counts = {c.topic: 0 for c in reader.connections}
        for c, _, _ in reader.messages():
            counts[c.topic] += 1
    return counts


def _odometry_count(bag: Path) -> int:
    return _rosbags_counts(bag).get("/quad/odom", 0)


def check_flight(box: Sandbox, key: str) -> None:
    """Exit 0, a bag with one odometry per tick from the first, its metadata what was asked for, a summary line."""
    ran = box.ran[key]
    _ok(ran)
    argv = shlex.split(key)
    bag = box.root / _option(key, "--bag", "") if "--bag" in argv else ran_bag(box, key)
    rate = float(_option(key, "--rate-hz", "10"))
    duration = float(_option(shlex.join(ran.argv), "--duration", "30"))
    assert _odometry_count(bag) == round(duration * rate), bag
    meta = read_metadata(bag)
    assert meta["controller"] == _option(key, "--controller", "nnmpc")
    assert meta["trajectory"] == _option(key, "--trajectory", "rd1")
    assert meta["plant"] == _option(key, "--plant", "builtin")
    assert float(meta["rate_hz"]) == rate
    assert "position RMSE" in ran.output and f"bag {_option(key, '--bag', 'bags/flight.mcap')}" in ran.output


def ran_bag(box: Sandbox, key: str) -> Path:
    """Where a flight without --bag left its bag (moved aside as it finished, by Sandbox.run)."""
    return box.root / "bags" / f"flight-{list(box.ran).index(key)}.mcap"


def check_a_k_off(box: Sandbox, key: str) -> None:
    """The sim flew with A_k = 0: every recorded transition is the drag-free model's, and not the default's."""
    from quad_common.params import QuadParams
    from resimulation import worst_transition_error

    check_flight(box, key)
    flight = read_flight(ran_bag(box, key))
    assert worst_transition_error(flight, QuadParams(A_k=0.0)) < 1e-9
    assert worst_transition_error(flight, QuadParams()) > 1e-6


def check_report(box: Sandbox, key: str) -> None:
    """report.md, metrics.json with one entry per bag, and non-empty figures."""
    ran = box.ran[key]
    _ok(ran)
    out = box.root / _option(key, "--out", "")
    assert (out / "report.md").read_text().startswith("# Flight report")
    metrics = json.loads((out / "metrics.json").read_text())
    bags = [a for a in shlex.split(key) if a.endswith(".mcap")]
    text = json.dumps(metrics)
    for bag in bags:
        assert Path(bag).stem in text
    figures = list(out.glob("*.png"))
    assert len(figures) >= 2 and all(f.stat().st_size > 1000 for f in figures)


def check_make_demo(box: Sandbox, key: str) -> None:
    _ok(box.ran[key])
    bags = box.root / "bags"
    assert _odometry_count(bags / "demo.mcap") == 20
    assert json.loads((bags / "demo.metrics.json").read_text())["ticks"] == 20
    assert (bags / "demo_report" / "report.md").exists()


def check_replay(box: Sandbox, key: str) -> None:
    """Exit 0; /tf (a type not installed here) named once as left out; every other message sent."""
    ran = box.ran[key]
    _ok(ran)
    assert ran.output.count("leaving out /tf") == 1
    counts = _rosbags_counts(box.root / "bags" / "demo.mcap")
    sent = sum(n for topic, n in counts.items() if topic not in ("/tf", "/clock", "/rosout", "/parameter_events"))
    assert f"sent {sent} messages" in ran.output


def check_recover(box: Sandbox, key: str) -> None:
    _ok(box.ran[key])
    fixed = box.root / "bags" / "crashed.fixed.mcap"
    assert 0 < _odometry_count(fixed) <= 20


def check_help(box: Sandbox, key: str) -> None:
    ran = box.ran[key]
    _ok(ran)
    assert "examples:" in ran.output and "--trajectory" in ran.output


def check_sweep(box: Sandbox, key: str) -> None:
    ran = box.ran[key]
    _ok(ran)
    for name in _option(shlex.join(ran.argv), "--controllers", "").split(","):
        assert f"| {name} |" in ran.output


def check_make_bench(box: Sandbox, key: str) -> None:
    ran = box.ran[key]
    _ok(ran)
    parts = json.loads((box.root / "bags" / "bench.json").read_text())
    controllers = json.loads((box.root / "bags" / "bench_controllers.json").read_text())
    assert parts and controllers and "p50" in ran.output
    # the issue "Speed"'s figures: the tick against its floor, and the sim's account of realtime flights
    assert parts["nnmpc_tick_floor_ms"] > 0 and parts["nnmpc_tick_over_floor"] >= 1.0, parts
    assert [(rt["rate_hz"], rt["compose"], rt["linearisation"]) for rt in parts["realtime"]] == [
        (50.0, False, "default"),
        (100.0, False, "default"),
        (100.0, True, "default"),
        (100.0, False, "rti"),
    ]
    assert parts["lockstep_nnmpc_composed"]["compose"] and not parts["lockstep_nnmpc"]["compose"]
    # the real-time iteration: prepared after each command in the node, the tick and the preparation apart
    assert (
        parts["lockstep_nnmpc_rti"]["node_prepare_ms"]["n"] > 0 and parts["lockstep_nnmpc"]["node_prepare_ms"] is None
    )
    assert parts["rti"]["rti_prepare"]["p50"] > 0 and 0 < parts["rti"]["max_command_difference"] < 0.05, parts["rti"]
    assert all(rt["ticks"] == rt["rate_hz"] * rt["sim_seconds"] and rt["late_ticks"] >= 0 for rt in parts["realtime"])
    assert "late" in ran.output and "floor" in ran.output
    # the recorder's scene, and its MarkerArray by hand against rosbags' serializer on the same ticks
    scene_keys = ("scene_ms", "scene_array_hand_ms", "scene_array_type_store_ms")
    assert all(parts[k]["n"] == 100 and parts[k]["p50"] > 0 for k in scene_keys), parts
    assert "rosbags' serializer" in ran.output
    # the issue "Scale out on Ray"'s figures: serial against 2 workers, back to back, the same results
    scale = json.loads((box.root / "bags" / "bench_scale.json").read_text())
    (pair,) = scale["pairs"].values()
    assert pair["serial_s"] > 0 and pair["parallel_s"] > 0 and pair["differences"] == [], pair
    assert pair["ceiling"]["ceiling"] > 0 and len(pair["ceiling"]["ceilings"]) == 3
    assert "speed-up" in ran.output and "ceiling" in ran.output


def check_node(box: Sandbox, key: str) -> None:
    """A node started as the README says ran until Ctrl-C and stopped cleanly."""
    ran = box.ran[key]
    assert ran.returncode == 0, ran.output[-3000:]


def check_recorder(box: Sandbox, key: str) -> None:
    """The hand-started graph flew: the recorder's bag holds odometry, references and commands."""
    check_node(box, key)
    topics = {topic for topic, n in _rosbags_counts(box.root / "bags" / "manual.mcap").items() if n}
    assert {"/quad/odom", "/quad/reference", "/quad/rotor_cmd", "/nnmpc/diagnostics"} <= topics, topics


def check_viz(box: Sandbox, key: str) -> None:
    """The live view served the hand-started graph on the README's port and stopped cleanly on Ctrl-C."""
    check_node(box, key)
    assert "Foxglove WebSocket server on ws://127.0.0.1:8765" in box.ran[key].output, box.ran[key].output[-2000:]


def check_node_help(box: Sandbox, key: str) -> None:
    ran = box.ran[key]
    _ok(ran)
    assert "mpc.q_velocity" in ran.output


def check_executables(box: Sandbox, key: str) -> None:
    ran = box.ran[key]
    _ok(ran)
    assert "nnmpc_controller node" in ran.output and "nnmpc_controller recorder" in ran.output


@dataclass(frozen=True)
class Elsewhere:
    """A command run by another test (``path::function``), or by this very run; ``needs`` are what it passes."""

    where: str
    needs: tuple[str, ...] = ()


def _function_source(where: str) -> str:
    path, name = where.split("::")
    tree = ast.parse((REPO / path).read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and node.name == name:
            return ast.unparse(node)
    raise AssertionError(f"{where}: no such function")


PIPELINE = "tests/nnmpc_controller/learning/test_model_pipeline.py::pipeline"
ROTORPY_BAG = "tests/nnmpc_controller/tools/test_flight_rates.py::rotorpy_bag"
CHECKS: dict[str, Callable[[Sandbox, str], None] | Elsewhere] = {
    "make demo": check_make_demo,
    ".venv/bin/nnmpc report bags/demo.mcap --out bags/demo_report": check_report,
    ".venv/bin/nnmpc replay bags/demo.mcap --rate 2 --clock": check_replay,
    ".venv/bin/nnmpc recover bags/crashed.mcap --out bags/crashed.fixed.mcap": check_recover,
    ".venv/bin/nnmpc report bags/rd1.mcap bags/rd2.mcap --out out/compare": check_report,
    ".venv/bin/nnmpc collect --out bags/train --flights 24 --seed 0": Elsewhere(
        PIPELINE, ("collect", "--out", "--flights", "--seed")
    ),
    ".venv/bin/nnmpc train --data bags/train --out models/mine": Elsewhere(PIPELINE, ("train", "--data", "--out")),
    ".venv/bin/nnmpc eval-model --model models/mine --data bags/test --out out/eval": Elsewhere(
        PIPELINE, ("eval-model", "--model", "--data", "--out")
    ),
    ".venv/bin/nnmpc fly --plant rotorpy --vehicle hummingbird --rate-hz 100 --controller rotorpy-se3"
    " --trajectory circle --param traj_gen:speed:=4.0 --duration 20 --bag bags/hb_se3.mcap": Elsewhere(
        ROTORPY_BAG, ("fly", "--plant", "rotorpy", "--vehicle", "hummingbird", "rotorpy-se3", "circle", "--bag")
    ),
    ".venv/bin/nnmpc report bags/hb_se3.mcap --out bags/hb_se3_report": Elsewhere(ROTORPY_BAG, ("report", "--out")),
    ".venv/bin/nnmpc fly --plant rotorpy --vehicle hummingbird --rate-hz 100 --controller rotorpy-se3 --trajectory circle": (
        Elsewhere(ROTORPY_BAG, ("fly", "--plant", "rotorpy", "--vehicle", "hummingbird", "--rate-hz", "rotorpy-se3"))
    ),
    ".venv/bin/nnmpc fly --help": check_help,
    ".venv/bin/nnmpc fly --param quad_sim:A_k:=0.0": check_a_k_off,
    ".venv/bin/nnmpc bench controllers --vehicle hummingbird --plant rotorpy --rate-hz 100 --speeds 2 4 8": check_sweep,
    "make bench": check_make_bench,
    ".venv/bin/nnmpc bench controllers --controllers nnmpc,mpc-oracle --trajectories rd1": Elsewhere(
        "tests/nnmpc_controller/analysis/test_bench_controllers.py::test_controller_bench_writes_consistent_json",
        ("bench", "controllers", "--controllers", "nnmpc,mpc-oracle", "--trajectories", "rd1"),
    ),
    "ros2 run nnmpc_controller recorder --ros-args -p bag_path:=bags/manual.mcap": check_recorder,
    "ros2 run nnmpc_controller viz --ros-args -p use_sim_time:=true -p port:=8765": check_viz,
    ".venv/bin/nnmpc fly --viz --mode realtime --duration 60": Elsewhere(
        "tests/nnmpc_controller/viz/test_live_view.py::live", ("fly", "--viz", "--viz-port")
    ),
    ".venv/bin/nnmpc layout --vehicle hummingbird --out out/hummingbird_layout.json": Elsewhere(
        "tests/nnmpc_controller/viz/test_layout_file.py::test_nnmpc_layout_prints_the_layout_and_writes_it",
        ("layout", "--vehicle", "hummingbird", "--out"),
    ),
    "ros2 run nnmpc_controller node --help": check_node_help,
    "ros2 pkg executables nnmpc_controller": check_executables,
    "make test": Elsewhere("Makefile::test", ("lint", "pytest tests")),
    "make lint": Elsewhere("Makefile::test", ("lint",)),
    "make test-fast": Elsewhere("Makefile::test-fast", ('-m "not graph and not slow"',)),
    "make experiment": Elsewhere(
        "tests/nnmpc_controller/analysis/test_experiments.py::quick_run", ("experiment", "paper", "--quick")
    ),
    ".venv/bin/nnmpc experiment paper --out /tmp/paper --quick --workers 2": Elsewhere(
        "tests/nnmpc_controller/analysis/test_experiments.py::quick_run",
        ("experiment", "paper", "--quick", "--out", "--workers", "2"),
    ),
    ".venv/bin/nnmpc collect --out bags/train --flights 24 --seed 0 --workers 2": Elsewhere(
        "tests/nnmpc_controller/tools/test_parallel_flights.py::_collect",
        ("collect", "--out", "--flights", "--workers"),
    ),
    ".venv/bin/nnmpc experiment paper --out /tmp/paper --quick": Elsewhere(
        "tests/nnmpc_controller/analysis/test_experiments.py::quick_run", ("experiment", "paper", "--quick", "--out")
    ),
    "make soak": Elsewhere("tests/robustness/test_soak_quick.py::test_a_short_soak_recovers_from_every_kind_of_fault"),
    "make colcon": Elsewhere(
        "tests/nnmpc_controller/tools/test_entry_points.py::test_colcon_builds_the_workspace_with_ament_executables",
        ("colcon", "build", "--base-paths"),
    ),
}
for _group in ("flights", "vehicles", "learning", "demo"):
    for _cmd in GROUPS[_group]:
        if _cmd.startswith(".venv/bin/nnmpc fly") and _cmd not in CHECKS:
            CHECKS[_cmd] = check_flight
for _cmd in GROUPS["nodes"]:
    CHECKS.setdefault(_cmd, check_node)


def check_param_set(box: Sandbox, key: str) -> None:
    """ros2cli's answer to a successful set."""
    ran = box.ran[key]
    _ok(ran)
    assert "Set parameter successful" in ran.output


def check_activate(box: Sandbox, key: str) -> None:
    """After `source .venv/bin/activate`, `ros2` and `nnmpc` are the venv's."""
    ran = box.ran[key]
    _ok(ran)
    assert ran.output.split() == [str(BIN / "ros2"), str(BIN / "nnmpc")]


def check_bag_info_json(box: Sandbox, key: str) -> None:
    """Per topic the count rosbags reads, and the flight's metadata."""
    ran = box.ran[key]
    _ok(ran)
    info = json.loads(ran.output)
    counts = _rosbags_counts(box.root / "bags" / "demo.mcap")
    assert {t["name"]: t["count"] for t in info["topics"]} == counts
    assert info["message_count"] == sum(counts.values()) and info["flight"]["controller"] == "nnmpc"
    assert info["duration_s"] == pytest.approx(1.9)  # 20 ticks of 0.1 s: the first at 0, the last at 1.9 s


def check_ros2_bag_info(box: Sandbox, key: str) -> None:
    """rosbag2's layout, with the counts rosbags reads."""
    ran = box.ran[key]
    _ok(ran)
    counts = _rosbags_counts(box.root / "bags" / "demo.mcap")
    assert f"Messages:          {sum(counts.values())}" in ran.output
    for topic, n in counts.items():
        assert f"Topic: {topic} | " in ran.output and f" | Count: {n} | Serialization Format: cdr" in ran.output


def check_interface_show(box: Sandbox, key: str) -> None:
    """The installed .msg text, line by line."""
    ran = box.ran[key]
    _ok(ran)
    msg = (Path(sys.prefix) / "share" / "nav_msgs" / "msg" / "Odometry.msg").read_text()
    assert ran.output.startswith(msg.rstrip("\n").split("\n")[0])
    lines = ran.output.splitlines()
    for line in msg.splitlines():
        assert line.rstrip() in lines, line


VERBS = "tests/nnmpc_controller/tools/ros2cli_compat/test_verbs.py"
for _cmd, _where, _needs in (
    ("ros2 topic list -t", "_live_phase", ("topic", "list", "-t")),
    ("ros2 topic echo /quad/odom --once", "live", ("topic", "echo", "/quad/odom", "--once")),
    ("ros2 topic hz /quad/odom", "_live_phase", ("topic", "hz", "/quad/odom")),
    ("ros2 topic info /quad/rotor_cmd -v", "_live_phase", ("topic", "info", "/quad/rotor_cmd", "-v")),
    ("ros2 node list", "_live_phase", ("node", "list")),
    ("ros2 node info /nnmpc_controller", "_live_phase", ("node", "info")),
    ("ros2 param list /nnmpc_controller", "_live_phase", ("param", "list")),
    ("ros2 param get /nnmpc_controller mpc.q_velocity", "_live_phase", ("param", "get", "mpc.q_velocity")),
    ("ros2 param dump /nnmpc_controller", "_live_phase", ("param", "dump")),
):
    CHECKS[_cmd] = Elsewhere(f"{VERBS}::{_where}", _needs)
CHECKS[".venv/bin/nnmpc bag info bags/demo.mcap --json"] = check_bag_info_json
CHECKS["ros2 bag info bags/demo.mcap"] = check_ros2_bag_info
CHECKS["ros2 interface show nav_msgs/msg/Odometry"] = check_interface_show
CHECKS["ros2 param set /nnmpc_controller mpc.q_velocity 1.0"] = check_param_set
CHECKS["source .venv/bin/activate"] = check_activate
CHECKS[
    "export AMENT_PREFIX_PATH=$PWD/ros2_ws/install/quad_common:$PWD/ros2_ws/install/quad_sim:"
    "$PWD/ros2_ws/install/traj_gen:$PWD/ros2_ws/install/nnmpc_controller:$AMENT_PREFIX_PATH"
] = Elsewhere(
    "tests/nnmpc_controller/tools/test_entry_points.py::test_colcon_builds_the_workspace_with_ament_executables",
    ("AMENT_PREFIX_PATH", "install"),
)
KEYS = {_key(k): k for k in CHECKS}


# ---------------------------------------------------------------- the tests


def test_every_readme_command_has_an_entry_and_every_entry_is_in_the_readme() -> None:
    commands = readme_commands((REPO / "README.md").read_text())
    assert len(commands) > 40  # the blocks were found
    assert sorted(set(commands) - set(KEYS)) == [], "README commands with no entry here"
    assert sorted(set(KEYS) - set(commands)) == [], "entries here that the README no longer shows"
    run_here = {_key(k) for group in GROUPS.values() for k in group}
    for key, check in CHECKS.items():
        assert (_key(key) in run_here) != isinstance(check, Elsewhere), key


def _makefile_target(target: str) -> str:
    lines = (REPO / "Makefile").read_text().splitlines()
    i = next(i for i, line in enumerate(lines) if line.startswith(f"{target}:"))
    body = [lines[i]]
    for line in lines[i + 1 :]:
        if not line.startswith("\t"):
            break
        body.append(line)
    return "\n".join(body)


@pytest.mark.parametrize("key", [k for k, c in CHECKS.items() if isinstance(c, Elsewhere)])
def test_a_command_run_elsewhere_is_run_there(key: str) -> None:
    check = CHECKS[key]
    assert isinstance(check, Elsewhere)
    path, name = check.where.split("::")
    source = _makefile_target(name) if path == "Makefile" else _function_source(check.where)
    for needed in check.needs:
        assert needed in source, f"{check.where} does not run {needed!r}"
    if key == "make test":
        assert "make test" in (REPO / ".ci" / "run").read_text()


@pytest.fixture(scope="module")
def boxes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Sandbox]:
    """Every group run once, two at a time, each in its own scratch root and ROS domain."""
    base = int(os.environ.get("ROS_DOMAIN_ID", "42"))
    groups = {
        name: Sandbox(tmp_path_factory.mktemp(f"readme_{name}"), (base + 20 + i) % 230) for i, name in enumerate(GROUPS)
    }
    for box in groups.values():
        (box.root / "bags").mkdir()
    with ThreadPoolExecutor(max_workers=3) as pool:  # lockstep flights wait on DDS more than they compute
        for future in [pool.submit(RUNNERS[name], box) for name, box in groups.items()]:
            future.result()
    for box in groups.values():  # where the time goes (`pytest -s` shows it)
        for key, ran in box.ran.items():
            print(f"{ran.seconds:6.1f} s  {key}")
    return {key: box for box in groups.values() for key in box.ran}


@pytest.mark.parametrize("key", [k for k, c in CHECKS.items() if not isinstance(c, Elsewhere)])
def test_the_readme_command_does_what_the_readme_says(boxes: dict[str, Sandbox], key: str) -> None:
    check = CHECKS[key]
    assert not isinstance(check, Elsewhere)
    assert key in boxes, f"{key!r} did not run"
    check(boxes[key], key)
