"""run_node's exit status: an error while running is 1, but the error a stop signal turns into inside a
pybind11 call (seen at Ctrl-C on the CI machine) is the stop itself, 0. Each case in its own process (rclpy)."""

from __future__ import annotations

import subprocess
import sys

import pytest

SCRIPT = """
import os, signal, sys
from quad_common.ros_support import run_node

class Node:
    def destroy_node(self):
        pass

def spin(node):
    if {signalled}:
        try:
            os.kill(os.getpid(), signal.SIGINT)  # our handler raises KeyboardInterrupt here
        except KeyboardInterrupt:
            pass
    raise RuntimeError("Unable to convert call argument '0' to Python object")

sys.exit(run_node(Node, args=[], spin=spin))
"""


@pytest.mark.parametrize(("signalled", "status"), [(False, 1), (True, 0)])
def test_an_error_is_status_1_unless_a_stop_signal_came_first(signalled, status):
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT.format(signalled=signalled)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == status, out.stderr
    assert ("[ERROR] RuntimeError" in out.stderr) == (not signalled)
