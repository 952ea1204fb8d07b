"""One lockstep rd1 flight through real processes and DDS, its bag read back by rosbags.

The flight runs once per module (about 10 s of wall time); the tests check
the graph's contract on what it recorded.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from netwatch import RtpsWatch, interfaces, send_rtps_probe_on_loopback
from nnmpc_controller.analysis.harness import fly_closed_loop
from nnmpc_controller.controllers import make_controller
from quad_common import QuadParams
from quad_sim import Simulator
from traj_gen import make_trajectory

pytestmark = pytest.mark.graph  # flies through the ROS 2 graph (processes and DDS); `make test-fast` leaves it out

DURATION = 30.0
TICKS = 300
GRAPH_TOPICS = ("/clock", "/quad/odom", "/quad/reference", "/quad/rotor_cmd", "/nnmpc/diagnostics")


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("flight")
    bag = out / "rd1.mcap"
    names = interfaces()
    with RtpsWatch(names, outgoing_only=True) as watch:
        proc = subprocess.run(
            [
                str(Path(sys.executable).parent / "nnmpc"),
                "fly",
                "--trajectory",
                "rd1",
                "--controller",
                "geometric",
                "--duration",
                str(DURATION),
                "--bag",
                str(bag),
                "--metrics",
                str(out / "metrics.json"),
                "--quiet",
            ],
            capture_output=True,
            text=True,
            timeout=240,
        )
        send_rtps_probe_on_loopback()  # the positive control for the watcher
    assert proc.returncode == 0, proc.stderr[-3000:]
    messages: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([bag]) as reader:
        for conn, t_ns, raw in reader.messages():
            messages.setdefault(conn.topic, []).append((t_ns, reader.deserialize(raw, conn.msgtype)))
    return {
        "bag": bag,
        "messages": messages,
        "watch": watch.counts,
        "metrics": json.loads((out / "metrics.json").read_text()),
    }


def _states(flight) -> np.ndarray:
    from quad_common.conversions import euler_from_quaternion

    rows = []
    for _, m in flight["messages"]["/quad/odom"]:
        p, q, v, w = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist.linear, m.twist.twist.angular
        phi, theta, psi = euler_from_quaternion(q.x, q.y, q.z, q.w)
        from quad_common import rotation_matrix

        v_world = rotation_matrix(phi, theta, psi) @ np.array([v.x, v.y, v.z])
        rows.append([p.x, p.y, p.z, phi, theta, psi, *v_world, w.x, w.y, w.z])
    return np.array(rows)


def test_every_graph_topic_has_one_message_per_tick(flight):
    counts = {topic: len(msgs) for topic, msgs in flight["messages"].items()}
    for topic in GRAPH_TOPICS:
        assert counts.get(topic) == TICKS, counts


def test_the_sims_account_says_every_lockstep_tick_was_answered(flight):
    statuses = flight["messages"]["/quad/sim_status"]
    # each simulated second, stamped with the tick just stepped: 0.9 s, 1.9 s, ..., 29.9 s
    assert [t for t, _ in statuses] == [k * 1_000_000_000 - 100_000_000 for k in range(1, int(DURATION) + 1)]
    last = {kv.key: kv.value for kv in statuses[-1][1].status[0].values}
    assert (last["ticks"], last["late_ticks"], last["missed_ticks"], last["commands"]) == ("300", "0", "0", "300")
    assert (flight["metrics"]["late_ticks"], flight["metrics"]["missed_ticks"]) == (0, 0)  # nnmpc report's


def test_odometry_is_10_hz_on_the_bag_clock(flight):
    times = np.array([t for t, _ in flight["messages"]["/quad/odom"]])
    np.testing.assert_array_equal(times, np.arange(TICKS) * 100_000_000)
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in flight["messages"]["/quad/odom"]]
    np.testing.assert_array_equal(stamps, times)


def test_a_tf_stream_follows_the_odometry(flight):
    tf = flight["messages"]["/tf"]
    odom = flight["messages"]["/quad/odom"]
    assert len(tf) == TICKS and [t for t, _ in tf] == [t for t, _ in odom]
    for (_, m), (_, o) in zip(tf[::50], odom[::50]):
        ts = m.transforms[0]
        assert (ts.header.frame_id, ts.child_frame_id) == ("world", "base_link")
        p = o.pose.pose.position
        assert (ts.transform.translation.x, ts.transform.translation.y, ts.transform.translation.z) == (p.x, p.y, p.z)


def test_a_scene_follows_the_odometry(flight):
    """/nnmpc/scene (visualization_msgs/MarkerArray, decoded by rosbags): one per odometry at its time, the
    vehicle in base_link, the flown line ending at the odometry's position, the reference line the horizon's."""
    scene = flight["messages"]["/nnmpc/scene"]
    odom = flight["messages"]["/quad/odom"]
    assert [t for t, _ in scene] == [t for t, _ in odom]
    references = {t: m for t, m in flight["messages"]["/quad/reference"]}
    for (t, m), (_, o) in zip(scene[::50], odom[::50]):
        by_ns = {}
        for marker in m.markers:
            by_ns.setdefault(marker.ns, []).append(marker)
        assert {mk.header.frame_id for mk in by_ns["vehicle"]} == {"base_link"} and len(by_ns["vehicle"]) == 9
        p = o.pose.pose.position
        last = by_ns["flown_path"][0].points[-1]
        assert (last.x, last.y, last.z) == (p.x, p.y, p.z)
        line = [(q.x, q.y, q.z) for q in by_ns["reference"][0].points]
        # the latest reference when the odometry came: this tick's or the one before (arrival order)
        candidates = [references.get(t), references.get(t - 100_000_000)]
        horizons = [
            [tuple(getattr(pt.transforms[0].translation, a) for a in "xyz") for pt in r.points] for r in candidates if r
        ]
        assert line in horizons or (t == 0 and line == []), t  # at tick 0 the first reference may come later


def test_command_of_tick_k_carries_the_time_of_odometry_k(flight):
    cmd_times = [t for t, _ in flight["messages"]["/quad/rotor_cmd"]]
    np.testing.assert_array_equal(cmd_times, np.arange(TICKS) * 100_000_000)


def test_the_clock_of_tick_k_goes_out_between_command_k_minus_1_and_odometry_k(flight):
    """Lockstep's order, by the senders' own timestamps (the recorder keeps them as publish time): the sim
    announces tick k's time as soon as tick k-1's command is in, steps, then sends tick k's odometry; so
    traj_gen builds tick k's reference while the sim steps."""
    from mcap.reader import make_reader

    sent: dict[str, dict[int, int]] = {}
    with open(flight["bag"], "rb") as f:
        for _, channel, m in make_reader(f).iter_messages(topics=["/clock", "/quad/odom", "/quad/rotor_cmd"]):
            sent.setdefault(channel.topic, {})[m.log_time] = m.publish_time
    clock, odom, cmd = sent["/clock"], sent["/quad/odom"], sent["/quad/rotor_cmd"]
    ticks = [k * 100_000_000 for k in range(TICKS)]
    assert sorted(clock) == sorted(odom) == sorted(cmd) == ticks
    assert clock[0] <= odom[0]
    for previous, t in itertools.pairwise(ticks):
        assert cmd[previous] <= clock[t] <= odom[t], (t, cmd[previous], clock[t], odom[t])


def test_recorded_transitions_agree_with_the_design_model(flight):
    """Re-simulate every tick from the recorded state and command: the next recorded state must follow."""
    states = _states(flight)
    commands = np.array([m.data for _, m in flight["messages"]["/quad/rotor_cmd"]])
    params = QuadParams()
    worst = 0.0
    for k in range(TICKS - 1):
        sim = Simulator(params, state=states[k])
        predicted = sim.step(commands[k], 0.1)
        worst = max(worst, float(np.abs(predicted - states[k + 1]).max()))
    assert worst < 1e-9, worst


def test_graph_flight_reproduces_the_in_process_loop(flight):
    params = QuadParams()
    log = fly_closed_loop(make_controller("geometric", params), make_trajectory("rd1"), DURATION, params)
    np.testing.assert_allclose(_states(flight), log.states, atol=1e-6)


def test_tracking_rmse_bound(flight):
    """Same bound as the in-process test (see test_controller.test_rd1_tracking_with_aerodynamics_on)."""
    assert flight["metrics"]["position_rmse_after_5s_m"] < 0.35
    assert flight["metrics"]["ticks"] == TICKS


def test_no_dds_packet_leaves_on_a_non_loopback_interface(flight):
    counts = flight["watch"]
    assert counts.get("lo", 0) > 0, "the watcher saw no RTPS on loopback: it is not working"
    leaked = {name: n for name, n in counts.items() if name != "lo" and n}
    assert not leaked, leaked


def test_bag_has_ros2_profile_and_schemas_with_dependencies(flight):
    from mcap.reader import make_reader

    with flight["bag"].open("rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    schemas = {s.name: s for s in summary.schemas.values()}
    odom = schemas["nav_msgs/msg/Odometry"]
    assert odom.encoding == "ros2msg" and b"MSG: std_msgs/Header" in odom.data
    assert all(c.message_encoding == "cdr" for c in summary.channels.values())
    assert summary.chunk_indexes and all(ci.compression == "zstd" for ci in summary.chunk_indexes)


def _nnmpc(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(Path(sys.executable).parent / "nnmpc"), *args], capture_output=True, text=True, timeout=timeout
    )


def test_realtime_mode_is_paced_by_the_wall_clock(tmp_path):
    """Odometry's publish times (wall clock, from DDS) are 0.1 s apart, not as fast as the graph goes."""
    from mcap.reader import make_reader

    bag = tmp_path / "rt.mcap"
    proc = _nnmpc("fly", "--mode", "realtime", "--duration", "3", "--bag", str(bag), "--quiet")
    assert proc.returncode == 0, proc.stderr[-2000:]
    with bag.open("rb") as f:
        sent = [m.publish_time for _, _, m in make_reader(f).iter_messages(topics=["/quad/odom"])]
    assert len(sent) == 30
    # A lower bound only (a slow machine cannot make it fail): lockstep sends 30 ticks in ~0.4 s.
    assert (sent[-1] - sent[0]) * 1e-9 >= 2.8


def _start_flight_and_wait(bag: Path, min_ticks: int = 20) -> subprocess.Popen:
    """A long realtime flight, returned once ``min_ticks`` of odometry are safely in the bag."""
    import time

    from nnmpc_controller.bags.reader import read_messages

    proc = subprocess.Popen(
        [
            str(Path(sys.executable).parent / "nnmpc"),
            "fly",
            "--mode",
            "realtime",
            "--duration",
            "60",
            "--bag",
            str(bag),
            "--quiet",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 90
    flown = 0
    while flown < min_ticks and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.5)
        if bag.exists() and bag.stat().st_size > 0:
            flown = sum(1 for _ in read_messages(bag, topics={"/quad/odom"}))
    assert flown >= min_ticks, "the flight did not start"
    return proc


def _children(pid: int) -> list[int]:
    return [int(p) for p in subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()]


@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_stopping_the_launcher_stops_every_node_and_finalises_the_bag(tmp_path, how):
    import os
    import signal
    import time

    bag = tmp_path / f"{how}.mcap"
    proc = _start_flight_and_wait(bag)
    nodes = _children(proc.pid)
    assert len(nodes) == 4
    try:
        os.kill(proc.pid, getattr(signal, how))
        proc.communicate(timeout=60)
        deadline = time.monotonic() + 30  # orphans of a SIGKILLed launcher get SIGINT from the kernel
        while time.monotonic() < deadline and any(os.path.exists(f"/proc/{pid}") and _alive(pid) for pid in nodes):
            time.sleep(0.2)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == (130 if how == "SIGTERM" else -9)
    assert not [pid for pid in nodes if _alive(pid)], "a node outlived the launcher"
    with AnyReader([bag]) as reader:  # finalised: rosbags needs the summary
        assert sum(1 for c, _, _ in reader.messages() if c.topic == "/quad/odom") >= 20


def _alive(pid: int) -> bool:
    """Running and not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.parametrize(
    "node, pattern",
    [
        ("nnmpc_controller", "nnmpc_controller.nodes.controller"),
        ("traj_gen", "traj_gen.node"),
        ("quad_sim", "quad_sim.node"),
        ("recorder", "nnmpc_controller.nodes.recorder"),
    ],
)
def test_killing_any_node_mid_flight_stops_the_graph_and_keeps_the_bag(tmp_path, node, pattern):
    import os
    import signal

    bag = tmp_path / "killed.mcap"
    proc = _start_flight_and_wait(bag)
    try:
        out = subprocess.run(
            ["pgrep", "-P", str(proc.pid), "-f", pattern], capture_output=True, text=True
        ).stdout.split()
        assert len(out) == 1, out
        others = [pid for pid in _children(proc.pid) if pid != int(out[0])]
        os.kill(int(out[0]), signal.SIGKILL)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1
    assert f"node '{node}'" in err and "-9" in err, err[-2000:]
    assert not [pid for pid in others if _alive(pid)], "a node outlived the flight"
    if node == "recorder":  # nobody could finish its file: the launcher rewrote it from the last complete chunk
        assert "finalised from its last complete chunk" in err
    with AnyReader([bag]) as reader:  # finalised: the summary is there and rosbags reads it
        n_odom = sum(1 for c, _, _ in reader.messages() if c.topic == "/quad/odom")
    assert n_odom >= 20


def test_a_launcher_started_with_sigint_ignored_still_stops_its_nodes(tmp_path):
    """A shell's background job inherits SIGINT as ignored; the nodes must still stop on it."""
    import signal

    bag = tmp_path / "bg.mcap"
    proc = subprocess.run(
        [str(Path(sys.executable).parent / "nnmpc"), "fly", "--duration", "2", "--bag", str(bag), "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    with AnyReader([bag]) as reader:
        assert sum(1 for c, _, _ in reader.messages() if c.topic == "/quad/odom") == 20


def test_bag_reader_reads_a_truncated_bag_and_rejects_a_corrupt_one(flight, tmp_path):
    from nnmpc_controller.bags.reader import BagReadError, read_flight, read_messages

    data = flight["bag"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])  # what a killed recorder leaves
    n_cut = sum(1 for topic, _, _ in read_messages(cut) if topic == "/quad/odom")
    assert 0 < n_cut < TICKS
    full = read_flight(flight["bag"])
    np.testing.assert_allclose(read_flight(cut).states, full.states[:n_cut])
    from mcap.reader import make_reader

    with flight["bag"].open("rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[1]  # corrupt the middle of the second chunk
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    bad = bytearray(data)
    bad[middle : middle + 64] = b"\xff" * 64
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(bytes(bad))
    with pytest.raises(BagReadError, match="corrupt"):
        list(read_messages(corrupt))
    for name, content in (("empty.mcap", b""), ("text.mcap", b"not a bag")):
        (tmp_path / name).write_bytes(content)
        with pytest.raises(BagReadError, match=name):
            read_flight(tmp_path / name)


def test_a_recorder_killed_mid_flight_loses_at_most_two_seconds(tmp_path, rclpy_context):
    """SIGKILL the recorder: the launcher names it; the file's complete chunks are read by our reader,
    and by rosbags once `nnmpc recover` has given it a summary; at most ~2 s of simulated time is lost."""
    import os
    import signal

    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock

    from nnmpc_controller.bags.reader import read_messages

    watcher = Node("kill_test_clock")
    sim_now = [0]
    watcher.create_subscription(
        Clock, "/clock", lambda m: sim_now.__setitem__(0, m.clock.sec * 10**9 + m.clock.nanosec), 10
    )
    bag = tmp_path / "crash.mcap"
    proc = _start_flight_and_wait(bag, min_ticks=30)
    try:
        for _ in range(20):
            rclpy_context.spin_once(watcher, timeout_sec=0.05)
        out = subprocess.run(
            ["pgrep", "-P", str(proc.pid), "-f", "nnmpc_controller.nodes.recorder"], capture_output=True, text=True
        ).stdout.split()
        os.kill(int(out[0]), signal.SIGKILL)
        killed_at = sim_now[0]
        _, err = proc.communicate(timeout=60)
    finally:
        watcher.destroy_node()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1 and "node 'recorder'" in err
    assert killed_at > 3_000_000_000
    odom = [t for _, t, _ in read_messages(bag, topics={"/quad/odom"})]
    assert odom and odom[-1] >= killed_at - 2_000_000_000, (odom[-1], killed_at)
    fixed = tmp_path / "fixed.mcap"
    out = subprocess.run(
        [str(Path(sys.executable).parent / "nnmpc"), "recover", str(bag), "--out", str(fixed)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    with AnyReader([fixed]) as reader:
        recovered = [t for c, t, _ in reader.messages() if c.topic == "/quad/odom"]
    assert recovered == sorted(odom)


def test_recover_refuses_a_corrupt_bag_and_leaves_no_file(flight, tmp_path):
    from mcap.reader import make_reader

    from nnmpc_controller.bags.reader import BagReadError, recover_bag

    data = bytearray(flight["bag"].read_bytes())
    with flight["bag"].open("rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[1]
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[middle : middle + 64] = b"\xff" * 64
    corrupt, dst = tmp_path / "corrupt.mcap", tmp_path / "fixed.mcap"
    corrupt.write_bytes(bytes(data))
    with pytest.raises(BagReadError, match=r"corrupt\.mcap"):
        recover_bag(corrupt, dst)
    assert not dst.exists()
