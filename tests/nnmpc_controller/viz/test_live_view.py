"""The live view end to end: ``nnmpc fly --viz`` in realtime, Foxglove's own client library decoding it.

One realtime flight with ``--viz`` on a free port. While it flies, the misbehaving client
(``client.mjs --garbage``: bad text and binary frames, a frame cut off mid-message, disconnects) goes first,
then a real client (``@foxglove/ws-protocol``'s FoxgloveClient; CDR decoded by ``@foxglove/rosmsg2-serialization``)
subscribes to every channel for a few seconds. Checked against exact answers: the channels and their schemas,
odometry at the flight's 10 Hz (the bag's ticks of the viewer's window, at most 5 % missing, while a frozen
raw client stays subscribed), a scene and a /tf at each of those stamps, every decoded position
equal to the bag's odometry at the same stamp, the layout's topics all served, and the flight and its bag
complete (the bridge did not slow or break the loop).
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from nnmpc_controller.nodes.viz import FORWARDED
from nnmpc_controller.viz.layout import layout_topics
from nnmpc_controller.viz.scene import SCENE_TOPIC, SCENE_TYPE

pytestmark = pytest.mark.graph

REPO = Path(__file__).resolve().parents[3]
CLIENT = REPO / "tests" / "foxglove_client" / "client.mjs"
NNMPC = str(Path(sys.executable).parent / "nnmpc")
DURATION = 12.0  # the garbage client, a stalled viewer and the viewer's window all fit, with room on a busy CI
TICKS = 120
TICK_NS = 100_000_000
VIEW_S = 4.0  # the viewer's window, from its first message
REALTIME = ("--mode", "realtime", "--duration", str(DURATION))
PATIENT = ("--summary", "--connect-timeout", "60", "--first-message-timeout", "60")  # the graph takes seconds to start
SERVED = {**FORWARDED, "/tf": "tf2_msgs/msg/TFMessage", SCENE_TOPIC: SCENE_TYPE}


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.startswith("{")]


def _frame(payload: bytes, opcode: int = 0x1) -> bytes:
    """A masked client frame (RFC 6455), mask zero: the payload goes as it is."""
    head = bytes([0x80 | opcode])
    n = len(payload)
    head += bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + n.to_bytes(2, "big")
    return head + b"\0\0\0\0" + payload


def _stalled_viewer(port: int) -> socket.socket:
    """A raw WebSocket client that subscribes to every channel and then never reads again (a frozen viewer)."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=60)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall(
        (
            f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
        ).encode()
    )
    data = b""
    while b"\r\n\r\n" not in data:
        data += sock.recv(65536)
    assert data.startswith(b"HTTP/1.1 101"), data[:200]
    data = data.split(b"\r\n\r\n", 1)[1]
    channels: dict[str, int] = {}
    while set(channels) < set(SERVED):  # text frames until every channel is advertised
        while len(data) < 4:
            data += sock.recv(65536)
        n, start = data[1] & 0x7F, 2
        if n == 126:
            n, start = int.from_bytes(data[2:4], "big"), 4
        elif n == 127:
            while len(data) < 10:
                data += sock.recv(65536)
            n, start = int.from_bytes(data[2:10], "big"), 10
        while len(data) < start + n:
            data += sock.recv(65536)
        payload, data = data[start : start + n], data[start + n :]
        message = json.loads(payload) if payload[:1] == b"{" else {}
        if message.get("op") == "advertise":
            channels.update({c["topic"]: c["id"] for c in message["channels"]})
    subscriptions = [{"id": i, "channelId": channels[topic]} for i, topic in enumerate(SERVED)]
    sock.sendall(_frame(json.dumps({"op": "subscribe", "subscriptions": subscriptions}).encode()))
    return sock  # and never read from again


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    node = shutil.which("node")
    if node is None or not (CLIENT.parent / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        pytest.fail(f"the Foxglove client needs Node and {CLIENT.parent / 'node_modules'}: run make setup")
    tmp = tmp_path_factory.mktemp("live_view")
    bag, port = tmp / "live.mcap", _free_port()
    url = f"ws://127.0.0.1:{port}"
    flight = subprocess.Popen(
        [NNMPC, "fly", "--viz", "--viz-port", str(port), *REALTIME, "--bag", str(bag), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    stalled = None
    try:
        garbage = subprocess.run(
            [node, str(CLIENT), "--url", url, "--garbage", "--connect-timeout", "60"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        stalled = _stalled_viewer(port)  # connected, subscribed and frozen while the real viewer watches
        viewer = subprocess.run(
            [node, str(CLIENT), "--url", url, "--topics", ",".join(SERVED), "--duration", str(VIEW_S), *PATIENT],
            capture_output=True,
            text=True,
            timeout=120,
        )
        _, err = flight.communicate(timeout=180)
    finally:
        if flight.poll() is None:
            flight.kill()
            flight.communicate()
        if stalled is not None:
            stalled.close()
    assert flight.returncode == 0, err[-3000:]
    odometry = {}
    with AnyReader([bag]) as reader:
        for conn, t_ns, raw in reader.messages():
            if conn.topic == "/quad/odom":
                odometry[t_ns] = reader.deserialize(raw, conn.msgtype).pose.pose.position
    lines = _lines(viewer.stdout)
    return {
        "garbage": garbage,
        "viewer": viewer,
        "messages": [line for line in lines if "topic" in line],
        "done": next(line for line in lines if line.get("done")),
        "odometry": odometry,
    }


def _by_topic(live, topic):
    return [m for m in live["messages"] if m["topic"] == topic]


def test_a_misbehaving_client_runs_every_step_and_the_bridge_keeps_serving(live):
    garbage = live["garbage"]
    assert garbage.returncode == 0, garbage.stderr[-2000:]
    steps = {line["garbage_step"]: line for line in _lines(garbage.stdout) if "garbage_step" in line}
    assert len(steps) >= 5 and all(step["ok"] for step in steps.values()), steps
    assert any("truncated" in name for name in steps), sorted(steps)  # a frame cut off mid-message
    still = steps["z_server_still_serving"]["detail"]  # after all of it, a fresh client is still served
    assert still["served"] and still["advertised"], still
    # and a real client after it is served everything (the next tests)
    assert live["viewer"].returncode == 0, live["viewer"].stderr[-2000:]


def test_every_channel_is_served_as_its_ros2_message(live):
    advertised = live["done"]["advertised"]
    assert live["done"]["subprotocol"] == "foxglove.sdk.v1"
    for topic, msg_type in SERVED.items():
        channel = advertised[topic]
        assert (channel["schemaName"], channel["schemaEncoding"], channel["encoding"]) == (msg_type, "ros2msg", "cdr")
    assert all(live["done"]["counts"][topic] > 0 for topic in SERVED), live["done"]["counts"]


def test_odometry_arrives_at_the_flights_rate(live):
    """Over the viewer's window, the ticks it got are the bag's ticks of that span, at most 5 % missing (a
    frozen viewer stays connected meanwhile; the bridge reads best effort at the lowest priority)."""
    stamps = [int(m["log_time_ns"]) for m in _by_topic(live, "/quad/odom")]
    assert stamps == sorted(set(stamps)) and len(stamps) >= 0.9 * VIEW_S * 10, len(stamps)
    flown = [t for t in live["odometry"] if stamps[0] <= t <= stamps[-1]]  # the bag's ticks of that span
    assert set(stamps) <= set(flown) and len(stamps) >= 0.95 * len(flown), (len(stamps), len(flown))
    for m in _by_topic(live, "/quad/odom"):  # the log time is the header stamp: simulated time
        assert int(m["log_time_ns"]) == m["stamp"]["sec"] * 10**9 + m["stamp"]["nanosec"]


def test_decoded_odometry_is_the_bags_odometry_at_the_same_stamp(live):
    for m in _by_topic(live, "/quad/odom"):
        p = live["odometry"][int(m["log_time_ns"])]
        assert (m["position"]["x"], m["position"]["y"], m["position"]["z"]) == (p.x, p.y, p.z)


def test_a_scene_and_a_tf_come_with_each_odometry(live):
    odom = {int(m["log_time_ns"]): m for m in _by_topic(live, "/quad/odom")}
    scenes = {int(m["log_time_ns"]): m for m in _by_topic(live, SCENE_TOPIC)}
    tf = {int(m["log_time_ns"]) for m in _by_topic(live, "/tf")}
    both = sorted(set(odom) & set(scenes))
    assert len(both) >= len(odom) - 2, (len(both), len(odom))  # the first may precede the scene's subscription
    assert len(tf & set(odom)) >= len(odom) - 2  # a /tf at (nearly) every odometry stamp too
    for t in both:
        markers = {(mk["ns"], mk["id"]): mk for mk in scenes[t]["markers"]}
        vehicle = [mk for (ns, _), mk in markers.items() if ns == "vehicle"]
        assert len(vehicle) == 9 and all(mk["frame_id"] == "base_link" and mk["frame_locked"] for mk in vehicle)
        last = markers[("flown_path", 0)]["last_point"]
        p = odom[t]["position"]
        assert (last["x"], last["y"], last["z"]) == (p["x"], p["y"], p["z"])  # the flown line ends at the vehicle


def test_the_scene_draws_the_reference_and_the_prediction_once_it_has_them(live):
    """The bridge joins the graph last and takes each topic in turn, so the first scenes may come before the
    first reference or prediction was taken; once a line is drawn it stays, and nearly every scene has both."""
    scenes = sorted(_by_topic(live, SCENE_TOPIC), key=lambda m: int(m["log_time_ns"]))
    for ns in ("reference", "predicted"):
        drawn = [next(mk for mk in m["markers"] if mk["ns"] == ns)["points_count"] > 0 for m in scenes]
        first = drawn.index(True)
        assert all(drawn[first:]), ns
        assert first <= 0.1 * len(drawn), (ns, first, len(drawn))


def test_the_shipped_layout_names_only_served_topics(live):
    layout = json.loads((REPO / "docs" / "foxglove" / "nnmpc.json").read_text())
    assert layout_topics(layout) <= set(live["done"]["advertised"])


def test_the_flight_with_the_bridge_is_complete(live):
    assert sorted(live["odometry"]) == [k * TICK_NS for k in range(TICKS)]
