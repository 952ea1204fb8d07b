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
    [("host:=localhost", "parameter 'host': 'localhost' is not an IP address"), ("vehicle:=no_such", "no_such")],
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
