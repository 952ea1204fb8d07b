"""``nnmpc bench viz``: what the live view costs the loop, with a viewer connected.

Realtime R_d1 flights with the NNMPC through the graph, in pairs: one without the live view, then one with
``--viz`` and a real Foxglove WebSocket client (``tests/foxglove_client/client.mjs``, Foxglove's own
``@foxglove/ws-protocol``) subscribed to every channel for the whole flight. The figure is the controller's
tick time (``compute_ms`` of ``/nnmpc/diagnostics``, read back from each bag), p50/p99 of all the ticks of
each kind, and their ratio in the same run; plus the ticks whose command came after the next odometry (the
recorder's publish times, wall clock) and what the viewer received. The pairs alternate so that a drift of
the machine's load falls on both kinds.
"""

from __future__ import annotations

import itertools
import json
import shutil
import socket
import subprocess
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

from nnmpc_controller.analysis.metrics import machine_description, percentiles

__all__ = ["DEFAULT_VIEWER", "run_viz_bench"]

DEFAULT_VIEWER = Path("tests/foxglove_client/client.mjs")  # relative to the repository root (make bench's folder)
VIEWED = "/clock,/quad/odom,/quad/reference,/quad/rotor_cmd,/nnmpc/diagnostics,/nnmpc/predicted_path,/tf,/nnmpc/scene"


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _tick_times_ms(bag: Path) -> list[float]:
    from nnmpc_controller.bags.reader import read_messages

    out = []
    for _, _, msg in read_messages(bag, {"/nnmpc/diagnostics"}):
        values = {kv.key: kv.value for kv in msg.status[0].values}
        if "compute_ms" in values:
            out.append(float(values["compute_ms"]))
    return out


def _topic_counts(bag: Path, topics: list[str]) -> Counter[str]:
    from mcap.reader import make_reader

    with bag.open("rb") as f:
        return Counter(channel.topic for _, channel, _ in make_reader(f).iter_messages(topics=topics))


def _late_ticks(bag: Path) -> tuple[int, int]:
    """(ticks whose command was published after the next odometry, ticks with a command and a next odometry).

    Paired by tick (the log time of both is the tick's simulated time), timed by the recorder's publish times
    (the DDS source timestamps, wall clock).
    """
    from mcap.reader import make_reader

    sent: dict[str, dict[int, int]] = {"/quad/odom": {}, "/quad/rotor_cmd": {}}
    with bag.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=list(sent)):
            sent[channel.topic][message.log_time] = message.publish_time
    ticks = sorted(sent["/quad/odom"])
    commands = sent["/quad/rotor_cmd"]
    pairs = [(commands[t], sent["/quad/odom"][nxt]) for t, nxt in itertools.pairwise(ticks) if t in commands]
    return sum(cmd > odom for cmd, odom in pairs), len(pairs)


def _fly(kind: str, bag: Path, duration: float, node: str, viewer: Path, received: Counter[str]) -> None:
    """One realtime R_d1 NNMPC flight into ``bag``; with the live view and the viewer when ``kind`` is "with"
    (what the viewer got is counted into ``received``)."""
    from nnmpc_controller.tools.launcher import FlightSpec, fly

    port = _free_port()
    spec = FlightSpec(
        trajectory="rd1",
        controller="nnmpc",
        duration=duration,
        mode="realtime",
        bag=bag,
        viz=kind == "with",
        viz_port=port,
    )
    client = None
    seen = bag.with_suffix(".viewer.jsonl")  # a file, not a pipe: a full pipe would stall the viewer
    if kind == "with":
        args = [node, str(viewer), "--url", f"ws://127.0.0.1:{port}", "--topics", VIEWED]
        args += ["--duration", str(duration + 60), "--connect-timeout", "60", "--summary"]
        with seen.open("w") as sink:
            client = subprocess.Popen(args, stdout=sink, stderr=subprocess.DEVNULL)
    try:
        fly(spec, progress=False)
    finally:
        if client is not None:
            client.terminate()
            client.wait(timeout=30)
            for line in seen.read_text().splitlines():
                if line.startswith('{"topic"'):
                    received[json.loads(line)["topic"]] += 1


def _print(results: dict[str, Any]) -> None:
    stats, flights = results["tick_ms"], results["flights"]
    print(
        f"live view cost: {results['pairs']} pair(s) of {flights['duration_s']:g} s realtime rd1 NNMPC flights, "
        "without / with --viz + a viewer"
    )
    print(f"{'tick compute [ms]':<24}{'p50':>9}{'p99':>9}{'max':>9}{'n':>7}")
    for kind in ("without", "with"):
        s = stats[kind]
        print(f"{kind + ' the live view':<24}{s['p50']:>9.3f}{s['p99']:>9.3f}{s['max']:>9.3f}{s['n']:>7}")
    print(f"with/without: p50 x{results['p50_ratio']:.3f}, p99 x{results['p99_ratio']:.3f} (target: p99 within 10 %)")
    for kind, values in results["p99_per_flight_ms"].items():
        print(f"p99 of each flight {kind}: " + ", ".join(f"{v:.2f}" for v in values) + " ms")
    for kind, v in results["late_ticks"].items():
        print(f"late ticks {kind}: {v['late']} of {v['ticks']} (command published after the next odometry)")
    received, held = results["viewer_received"], results["bags_hold"]
    print(
        "viewer received (of what the bags hold): "
        + ", ".join(f"{t} {received.get(t, 0)}/{n}" for t, n in held.items())
    )
    verdict = "met" if results["target_p99_within_10_percent"] else "NOT MET"
    if results["pairs"] == 1 and results["tick_ms"]["with"]["n"] < 100:
        verdict += " (--quick: too few ticks for a p99 to mean anything)"
    print(f"target p99 within 10 %: {verdict}")


def run_viz_bench(
    *, quick: bool = False, out: Path | None = None, viewer: Path = DEFAULT_VIEWER, pairs: int | None = None
) -> int:
    """Fly the pairs and print the figures; 2 when the viewer (``make setup`` installs it) is missing."""
    node = shutil.which("node")
    if node is None or not viewer.is_file() or not (viewer.parent / "node_modules").is_dir():
        print(f"nnmpc bench viz: the viewer {viewer} (Node, npm ci) is missing: run make setup", flush=True)
        return 2
    duration = 2.0 if quick else 30.0
    pairs = pairs or (1 if quick else 3)
    ticks: dict[str, list[float]] = {"without": [], "with": []}
    per_flight: dict[str, list[float]] = {"without": [], "with": []}  # each flight's p99: the noise between flights
    late: dict[str, list[int]] = {"without": [0, 0], "with": [0, 0]}
    received: Counter[str] = Counter()
    recorded: Counter[str] = Counter()  # what the "with" bags hold of the viewed topics: what there was to see
    with tempfile.TemporaryDirectory(prefix="nnmpc_bench_viz_") as tmp:
        for i in range(pairs):
            for kind in ("without", "with"):
                bag = Path(tmp) / f"{kind}_{i}.mcap"
                _fly(kind, bag, duration, node, viewer, received)
                if kind == "with":
                    recorded.update(_topic_counts(bag, VIEWED.split(",")))
                flown = _tick_times_ms(bag)
                ticks[kind] += flown
                per_flight[kind].append(percentiles([t * 1e-3 for t in flown], 1e3)["p99"])
                n_late, n = _late_ticks(bag)
                late[kind][0] += n_late
                late[kind][1] += n
    stats = {kind: percentiles([t * 1e-3 for t in values], 1e3) for kind, values in ticks.items()}
    results: dict[str, Any] = {
        "machine": machine_description(),
        "flights": {"trajectory": "rd1", "controller": "nnmpc", "mode": "realtime", "duration_s": duration},
        "pairs": pairs,
        "tick_ms": stats,
        "p50_ratio": stats["with"]["p50"] / stats["without"]["p50"],
        "p99_ratio": stats["with"]["p99"] / stats["without"]["p99"],
        "p99_per_flight_ms": per_flight,
        "late_ticks": {kind: {"late": v[0], "ticks": v[1]} for kind, v in late.items()},
        "viewer_received": dict(sorted(received.items())),
        "bags_hold": dict(sorted(recorded.items())),
    }
    results["target_p99_within_10_percent"] = results["p99_ratio"] < 1.10
    _print(results)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(results, indent=2) + "\n")
    return 0
