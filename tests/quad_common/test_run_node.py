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


TEARDOWN = """
import sys, time
from quad_common.ros_support import run_node

class Node:
    def close(self):
        print("closed", flush=True)

    def destroy_node(self):
        time.sleep({hang_s})  # a DDS teardown that does not end

sys.exit(run_node(Node, args=[], spin=lambda node: None))
"""


@pytest.mark.parametrize("hang_s", [0.0, 60.0])
def test_a_teardown_that_hangs_after_the_node_closed_ends_the_process_with_its_status(hang_s):
    """After close: ACK_WAIT_S + TEARDOWN_LIMIT_S (4 s), then a warning and the run's status (0); a teardown that
    ends leaves no warning and no timer behind."""
    import time

    from quad_common.ros_support import ACK_WAIT_S, TEARDOWN_LIMIT_S

    start = time.monotonic()
    out = subprocess.run(
        [sys.executable, "-c", TEARDOWN.format(hang_s=hang_s)], capture_output=True, text=True, timeout=60
    )
    elapsed = time.monotonic() - start
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("closed"), out.stdout
    hung = "teardown did not end within 4 s of the node's close" in out.stderr
    assert hung == (hang_s > 0), out.stderr
    if hang_s:
        assert ACK_WAIT_S + TEARDOWN_LIMIT_S <= elapsed < hang_s  # the watchdog, not the sleep, ended it
