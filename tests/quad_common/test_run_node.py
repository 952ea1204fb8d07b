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


SPIN = """
import gc, json, sys
import rclpy
from rclpy.node import Node
from quad_common.ros_support import apply_ros_env_defaults, spin_node

apply_ros_env_defaults()
rclpy.init(args=[])
node = Node("freeze_probe")
seen = {}

def probe():
    if not seen:
        garbage = [[i] for i in range(1000)]  # a tick's allocations: tracked, not frozen
        seen.update(frozen=gc.get_freeze_count(), tracked=len(gc.get_objects()), mine=len(garbage))
        rclpy.try_shutdown()

node.create_timer(0.01, probe)
before = len(gc.get_objects())
spin_node(node)
print(json.dumps({**seen, "before": before}))
"""


def test_spin_node_freezes_the_start_up_heap_so_a_full_collection_traverses_only_the_loops_objects():
    """A real rclpy node spun by spin_node: in its first callback every object alive at the start (rclpy's, the
    node's) is in the permanent generation and the collector tracks only what the loop made since."""
    import json

    out = subprocess.run([sys.executable, "-c", SPIN], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert seen["before"] > 10_000  # rclpy's heap
    assert seen["frozen"] >= 0.95 * seen["before"]
    assert seen["mine"] + 1 <= seen["tracked"] < seen["mine"] + 0.05 * seen["before"]


HELD_GIL = """
import ctypes, sys
from quad_common.ros_support import run_node

class Node:
    def close(self):
        print("closed", flush=True)

    def destroy_node(self):
        ctypes.PyDLL(None).sleep(60)  # libc's sleep called with the GIL held: no Python thread can run

sys.exit(run_node(Node, args=[], spin=lambda node: None))
"""


def test_a_teardown_that_hangs_holding_the_gil_is_ended_by_the_backstop_and_the_launcher_sees_why(tmp_path):
    """The watchdog thread cannot run while the GIL is held (no warning from it); the C backstop ends the
    process with status 1, the tracebacks on stderr. The launcher reads that log as a hung teardown after the
    node's work (its status forgiven), unless the node had reported an error."""
    from nnmpc_controller.tools.launcher import _forgive_hung_teardowns, _teardown_hung
    from quad_common.ros_support import teardown_hung

    out = subprocess.run([sys.executable, "-c", HELD_GIL], capture_output=True, text=True, timeout=60)
    assert out.returncode == 1, out.stderr
    assert out.stdout.startswith("closed"), out.stdout
    assert "teardown did not end" not in out.stderr  # the Python watchdog never ran
    assert teardown_hung(out.stderr), out.stderr
    assert "in destroy_node" in out.stderr and "in run_node" in out.stderr  # where it hung
    (tmp_path / "traj_gen.log").write_text("[INFO] published 30 reference horizons\n" + out.stderr)
    assert _teardown_hung(tmp_path, "traj_gen")
    (tmp_path / "quad_sim.log").write_text("[ERROR] RuntimeError: boom\n" + out.stderr)
    assert not _teardown_hung(tmp_path, "quad_sim")  # a real error first: the status stands
    (tmp_path / "recorder.log").write_text("[INFO] closed the bag\nTimeout (not ours)\n")
    assert not _teardown_hung(tmp_path, "recorder")
    assert not _teardown_hung(tmp_path, "missing")
    codes = {"traj_gen": 1, "quad_sim": 1, "recorder": 0, "nnmpc_controller": -9}
    _forgive_hung_teardowns(codes, tmp_path)
    assert codes == {"traj_gen": 0, "quad_sim": 1, "recorder": 0, "nnmpc_controller": -9}


def test_log_throttle_lets_one_message_per_key_and_period_through():
    from quad_common.ros_support import LogThrottle

    now = [100.0]
    throttle = LogThrottle(clock=lambda: now[0])
    assert throttle("a", 5.0) and not throttle("a", 5.0)
    assert throttle("b", 1.0)  # each key on its own
    now[0] = 104.99
    assert not throttle("a", 5.0)
    now[0] = 105.0
    assert throttle("a", 5.0) and not throttle("a", 5.0)
    assert throttle("b", 1.0)


THROTTLED = """
import json, sys, time
import rclpy
from quad_common.ros_support import LogThrottle, apply_ros_env_defaults

apply_ros_env_defaults()
rclpy.init(args=[])
logger = rclpy.create_node("throttle_probe").get_logger()
throttle = LogThrottle()
throttle("w", 5.0)
t0 = time.perf_counter()
for _ in range(200):
    logger.warning("rclpy's", throttle_duration_sec=5.0)
t1 = time.perf_counter()
for _ in range(200):
    if throttle("w", 5.0):
        logger.warning("ours")
t2 = time.perf_counter()
print(json.dumps({"rclpy_us": (t1 - t0) / 200 * 1e6, "ours_us": (t2 - t1) / 200 * 1e6}))
"""


def test_a_throttled_message_costs_no_logger_call():
    """rclpy's throttle finds its caller (inspect) before it drops the message; ours decides first. Both
    drop every repeat here (rclpy's lets its first through); the costs are printed, not asserted (a
    wall-clock figure)."""
    import json

    out = subprocess.run([sys.executable, "-c", THROTTLED], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stderr.count("rclpy's") == 1 and "ours" not in out.stderr, out.stderr
    print(json.loads(out.stdout.strip().splitlines()[-1]))


EVENTS = """
import json, os, signal, sys
import rclpy
from std_msgs.msg import String
from quad_common.ros_support import _raise_keyboard_interrupt, apply_ros_env_defaults, spin_node, with_message_info

apply_ros_env_defaults()
rclpy.init(args=[])
signal.signal(signal.SIGINT, _raise_keyboard_interrupt)
node = rclpy.create_node("events_probe")
got = {"raw": 0, "typed": 0, "ticks": 0, "info": []}
pub = node.create_publisher(String, "/events_probe", 10)


def on_raw(msg):
    got["raw"] += isinstance(msg, bytes)


def on_typed(msg):
    got["typed"] += msg.data == "x"


def on_info(msg, info):
    assert isinstance(msg, bytes), type(msg)
    got["info"].append([info["source_timestamp"], info["received_timestamp"]])


def tick():
    got["ticks"] += 1
    pub.publish(String(data="x"))
    if got["ticks"] == 30:
        os.kill(os.getpid(), signal.SIGINT)  # a stop, inside a callback


node.create_subscription(String, "/events_probe", on_raw, 10, raw=True)
node.create_subscription(String, "/events_probe", on_typed, 10)
node.create_subscription(String, "/events_probe", with_message_info(on_info), 10, raw=True)
node.create_timer(0.01, tick)
try:
    spin_node(node, events=sys.argv[1] == "events")
    print(json.dumps({"interrupted": False}))
except KeyboardInterrupt as exc:
    restored = signal.getsignal(signal.SIGINT) is _raise_keyboard_interrupt
    print(json.dumps({"interrupted": str(exc), "restored": restored, **got}))
"""


@pytest.mark.parametrize("executor", ["events", "python"])
def test_spin_node_serves_raw_and_typed_messages_the_message_info_and_timers_and_stops_on_a_signal(executor):
    """A real node on rclpy's EventsExecutor or the Python one: raw and typed subscriptions, one taking the
    message info through ``with_message_info`` (the recorder's publish times), and a timer served; SIGINT
    inside a callback ends the spin with KeyboardInterrupt. On the EventsExecutor (the case ``stop_on_signal``
    is for) it is raised after the spin, not inside the callback, where the C++ executor would log a FATAL
    exception, and the process's own handler is back; the Python executor keeps the process's handler, which
    raises inside the callback, as it always did."""
    import json

    out = subprocess.run([sys.executable, "-c", EVENTS, executor], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert seen["interrupted"] == "signal 2" and seen["restored"], seen
    assert seen["ticks"] == 30 and seen["raw"] >= 1 and seen["typed"] >= 1, seen
    stamps = seen["info"]
    assert len(stamps) == seen["raw"], seen  # the same messages as the plain raw subscription
    sources = [source for source, _ in stamps]
    assert sources == sorted(sources) and sources[0] > 0, stamps  # publish times, in publishing order
    assert all(received >= source for source, received in stamps), stamps
    assert "FATAL" not in out.stderr and "Traceback" not in out.stderr, out.stderr


PLAIN_INFO = """
import rclpy
from rclpy.experimental import EventsExecutor
from std_msgs.msg import String
from quad_common.ros_support import apply_ros_env_defaults

apply_ros_env_defaults()
rclpy.init(args=[])
node = rclpy.create_node("plain_info_probe")
node.create_subscription(String, "/plain_info_probe", lambda msg, info: None, 10, raw=True)
pub = node.create_publisher(String, "/plain_info_probe", 10)
node.create_timer(0.01, lambda: pub.publish(String(data="x")))
executor = EventsExecutor(context=node.context)
executor.add_node(node)
for _ in range(200):
    executor.spin_once(timeout_sec=0.05)
print("served")
"""


def test_the_pinned_events_executor_still_fails_on_a_plain_two_argument_callback():
    """Why ``with_message_info`` exists: the pinned rclpy's EventsExecutor calls a (msg, info) callback with
    one tuple and fails. If an rclpy update fixes that, this test says the adapter can go."""
    out = subprocess.run([sys.executable, "-c", PLAIN_INFO], capture_output=True, text=True, timeout=60)
    assert out.returncode != 0 and "served" not in out.stdout, (out.stdout, out.stderr)
    assert "SystemError" in out.stderr, out.stderr
