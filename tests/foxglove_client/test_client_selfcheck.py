"""The Node Foxglove client against the real server of the Python SDK (no ROS graph): exact decoded values,
then the misbehaving client (``--garbage``), then a normal client again, still served.

The server is ``fake_bridge.py`` (foxglove.start_server with ros2msg/cdr channels of rclpy-serialized
messages, the project's own schema text); the client is ``client.mjs`` with the pinned npm packages in
``tests/foxglove_client/node_modules`` (``npm ci --prefix tests/foxglove_client``, part of ``make setup``).
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from fake_bridge import TOPICS, expected, stamp_ns, tick_of

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
CLIENT = HERE / "client.mjs"
RATE_HZ = 20.0
NODE_PACKAGES = ("@foxglove/ws-protocol", "@foxglove/rosmsg", "@foxglove/rosmsg2-serialization", "ws")


def _node() -> str:
    node = shutil.which("node")
    missing = [p for p in NODE_PACKAGES if not (HERE / "node_modules" / p / "package.json").is_file()]
    if node is None or missing:
        pytest.fail(
            f"the Foxglove client needs Node 20 and its npm packages in {HERE / 'node_modules'} "
            f"(node: {node}, missing: {missing}): run make setup (npm ci --prefix tests/foxglove_client)"
        )
    return node


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _run_client(node: str, port: int, *args: str, timeout: float = 20.0) -> tuple[int, list[dict], str]:
    proc = subprocess.run(
        [node, str(CLIENT), "--url", f"ws://127.0.0.1:{port}", "--connect-timeout", "10", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=HERE,
    )
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.strip()]
    return proc.returncode, lines, proc.stderr


def _check_messages(lines: list[dict]) -> None:
    """Every message decodes to exactly what the fake bridge sent for its tick."""
    *messages, done = lines
    assert done["done"] is True, done
    assert done["errors"] == [], done["errors"]
    assert done["missing"] == []
    assert done["subprotocol"] == "foxglove.sdk.v1"
    assert done["advertised"]["/quad/odom"] == {
        "schemaName": "nav_msgs/msg/Odometry",
        "schemaEncoding": "ros2msg",
        "encoding": "cdr",
    }
    assert done["advertised"]["/nnmpc/scene"]["schemaName"] == "visualization_msgs/msg/MarkerArray"
    assert done["advertised"]["/fake/opaque"]["encoding"] == "x-opaque"
    assert done["decoded"]["/fake/opaque"] == 0
    assert all(done["counts"][t] >= 1 for t in TOPICS), done["counts"]
    assert len(messages) == sum(done["counts"].values())
    for m in messages:
        log_time = int(m["log_time_ns"])
        k = tick_of(log_time, RATE_HZ)
        assert log_time == stamp_ns(k, RATE_HZ)
        want = expected(k, RATE_HZ)
        if m["topic"] == "/quad/odom":
            assert m["stamp"] == want["stamp"]
            assert m["position"] == want["position"]  # exact: the same doubles, through CDR
        elif m["topic"] == "/nnmpc/scene":
            (marker,) = m["markers"]
            assert marker == {
                "ns": "path",
                "id": 7,
                "type": 4,
                "frame_id": "world",
                "frame_locked": True,
                "points_count": k + 1,
                "last_point": want["position"],
            }
        elif m["topic"] == "/fake/status":
            assert "stamp" not in m and "position" not in m
        else:
            assert m["topic"] == "/fake/opaque"
            assert (m["undecoded"], m["encoding"], m["bytes"]) == (True, "x-opaque", 4)


def test_client_decodes_the_sdk_server_and_survives_garbage():
    node = _node()
    port = _free_port()
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(REPO / "src" / p) for p in ("quad_common", "quad_sim", "traj_gen", "nnmpc_controller")]
        + [env.get("PYTHONPATH", "")]
    )
    bridge = subprocess.Popen(
        [sys.executable, str(HERE / "fake_bridge.py"), "--port", str(port), "--rate", str(RATE_HZ), "--duration", "30"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        # Started together: the client retries until the server listens.
        topics = ",".join(TOPICS)
        rc, lines, err = _run_client(node, port, "--topics", topics, "--summary", "--max-messages", "12")
        assert rc == 0, (err, lines[-1:], bridge.poll())
        _check_messages(lines)

        rc, steps, err = _run_client(node, port, "--garbage")
        assert rc == 0, (err, steps)
        assert all(s["ok"] for s in steps), steps
        names = [s["garbage_step"] for s in steps]
        assert any(n.startswith("a_") for n in names) and any(n.startswith("b_") for n in names)
        assert any(n.startswith("c_") for n in names)
        assert steps[-1]["garbage_step"] == "z_server_still_serving" and steps[-1]["detail"]["served"], steps[-1]
        assert bridge.poll() is None, "the server died of the garbage"

        rc, lines, err = _run_client(node, port, "--topics", topics, "--summary", "--max-messages", "8")
        assert rc == 0, (err, lines[-1:])
        _check_messages(lines)
        assert lines[-1]["connect_attempts"] == 1
    finally:
        bridge.terminate()
        try:
            out, bridge_err = bridge.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            bridge.kill()
            out, bridge_err = bridge.communicate()
    assert bridge.returncode == 0, bridge_err
    assert json.loads(out.splitlines()[0])["ready"] is True
