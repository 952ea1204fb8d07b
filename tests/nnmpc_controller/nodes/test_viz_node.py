"""The viz node's refusals: a port in use, a host that is not an address, a bad vehicle (exit 2, named)."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROS2 = str(Path(sys.executable).parent / "ros2")
NNMPC = str(Path(sys.executable).parent / "nnmpc")


@pytest.fixture
def taken_port():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        yield sock.getsockname()[1]


def _viz(*params: str) -> subprocess.CompletedProcess[str]:
    args = [ROS2, "run", "nnmpc_controller", "viz", "--ros-args"]
    for p in params:
        args += ["-p", p]
    return subprocess.run(args, capture_output=True, text=True, timeout=60)


def test_a_port_in_use_exits_2_naming_it(taken_port):
    out = _viz(f"port:={taken_port}")
    assert out.returncode == 2, out.stderr
    assert f"cannot serve on 127.0.0.1:{taken_port}" in out.stderr and "in use" in out.stderr


@pytest.mark.parametrize(
    ("param", "message"),
    [
        ("host:=localhost", "parameter 'host': 'localhost' is not an IP address"),
        ("host:=0.0.0.0", "parameter 'host': 0.0.0.0 is not a loopback address"),
        ("vehicle:=no_such", "no_such"),
    ],
)
def test_a_bad_parameter_exits_2_naming_it(param, message):
    out = _viz(param, "port:=0")
    assert out.returncode == 2 and message in out.stderr, out.stderr


def test_fly_refuses_a_viz_port_in_use_before_starting_anything(taken_port, tmp_path):
    bag = tmp_path / "never.mcap"
    out = subprocess.run(
        [NNMPC, "fly", "--viz", "--viz-port", str(taken_port), "--bag", str(bag), "--quiet"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2, out.stderr
    assert f"--viz-port {taken_port}: 127.0.0.1:{taken_port} is in use" in out.stderr
    assert not bag.exists() and not bag.with_suffix(".logs").exists()


def test_the_launchers_default_port_is_the_nodes():
    from nnmpc_controller.nodes.viz import DEFAULT_HOST, DEFAULT_PORT
    from nnmpc_controller.tools.launcher import VIZ_PORT, FlightSpec

    assert VIZ_PORT == DEFAULT_PORT == FlightSpec().viz_port and DEFAULT_HOST == "127.0.0.1"
    assert FlightSpec(params={"viz": {"port": "9100"}}).served_port == 9100  # --param viz:port:=N counts


def test_a_port_whose_connections_linger_in_time_wait_is_free_for_fly(tmp_path):
    """A bridge stopped with a viewer connected leaves TIME_WAIT sockets on its port; it can listen again."""
    from nnmpc_controller.tools.launcher import _check_port_free

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as server:
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = server.getsockname()[1]
        client = socket.create_connection(("127.0.0.1", port))
        accepted, _ = server.accept()
        accepted.close()  # the server side closes first: its end waits in TIME_WAIT
        client.close()
    _check_port_free(port)  # no error: nothing listens there any more


def test_a_live_view_that_cannot_start_does_not_fail_the_flight(tmp_path):
    """The live view is best effort: it exits 2 (a bad vehicle), fly warns and flies on; the bag is complete."""
    bag = tmp_path / "flown.mcap"
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port = str(sock.getsockname()[1])
    short = ("--duration", "0.5", "--bag", str(bag), "--quiet")
    out = subprocess.run(
        [NNMPC, "fly", "--viz", "--viz-port", port, "--param", "viz:vehicle:=no_such", *short],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "warning: the live view exited with status 2" in out.stderr
    from nnmpc_controller.bags.reader import read_flight

    assert read_flight(bag).commands.shape == (5, 4)
