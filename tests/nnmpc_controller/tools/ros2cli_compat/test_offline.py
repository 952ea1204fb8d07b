"""The ``ros2`` verbs that need no graph, and the pieces the graph verbs print with, against exact answers.

``interface show`` against the installed .msg files, ``bag info`` against a bag written here, the YAML of
``topic echo`` parsed back, ros2cli's ``hz`` statistics, ``param`` value labels and nesting, and the
hand-over to a real ros2cli (a fake ``ros2cli`` package on PYTHONPATH).
"""

from __future__ import annotations

import array
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterValue
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from nnmpc_controller.bags.recorder import McapRecorder, OfferedQos, offered_qos_yaml
from nnmpc_controller.tools.ros2cli_compat import main
from nnmpc_controller.tools.ros2cli_compat.bag import format_size, format_time_point
from nnmpc_controller.tools.ros2cli_compat.message_yaml import message_to_yaml
from nnmpc_controller.tools.ros2cli_compat.param import get_label, nest_parameters
from nnmpc_controller.tools.ros2cli_compat.topic import HzStats, choose_qos

BIN = Path(sys.executable).parent
SHARE = Path(sys.prefix) / "share"


def ros2(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """The installed ``ros2`` script, as a user runs it."""
    return subprocess.run([str(BIN / "ros2"), *args], capture_output=True, text=True, timeout=60, env=env)


def ros2_here(capsys: pytest.CaptureFixture[str], *args: str) -> subprocess.CompletedProcess[str]:
    """The same command line through ``main`` in this process (no graph needed, no interpreter start)."""
    rc = main(list(args))
    out = capsys.readouterr()
    return subprocess.CompletedProcess(args, rc, out.out, out.err)


def _file_lines(type_name: str) -> list[str]:
    package, kind, name = type_name.split("/")
    return [line.rstrip() for line in (SHARE / package / kind / f"{name}.{kind}").read_text().splitlines()]


def test_interface_show_prints_a_flat_type_as_its_file():
    out = ros2("interface", "show", "builtin_interfaces/msg/Time")
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == _file_lines("builtin_interfaces/msg/Time")


ODOMETRY_NESTED = [  # ros2cli's expansion: each nested type one tab deeper, without its comments and blank lines
    "\tbuiltin_interfaces/Time stamp",
    "\t\tint32 sec",
    "\t\tuint32 nanosec",
    "\tstring frame_id",
    "\tPose pose",
    "\t\tPoint position",
    "\t\t\tfloat64 x",
    "\t\t\tfloat64 y",
    "\t\t\tfloat64 z",
    "\t\tQuaternion orientation",
    "\t\t\tfloat64 x 0",
    "\t\t\tfloat64 y 0",
    "\t\t\tfloat64 z 0",
    "\t\t\tfloat64 w 1",
    "\tfloat64[36] covariance",
    "\tTwist twist",
    "\t\tVector3  linear",
    "\t\t\tfloat64 x",
    "\t\t\tfloat64 y",
    "\t\t\tfloat64 z",
    "\t\tVector3  angular",
    "\t\t\tfloat64 x",
    "\t\t\tfloat64 y",
    "\t\t\tfloat64 z",
    "\tfloat64[36] covariance",
]


def test_interface_show_expands_nested_types_one_tab_deeper_as_ros2cli(capsys):
    lines = ros2_here(capsys, "interface", "show", "nav_msgs/msg/Odometry").stdout.splitlines()
    assert [line for line in lines if not line.startswith("\t")] == _file_lines("nav_msgs/msg/Odometry")
    assert [line for line in lines if line.startswith("\t")] == ODOMETRY_NESTED
    assert lines.index("\tbuiltin_interfaces/Time stamp") == lines.index("std_msgs/Header header") + 1


def test_interface_show_a_service_and_without_comments(capsys):
    shown = ros2_here(capsys, "interface", "show", "std_srvs/srv/Trigger").stdout.splitlines()
    assert shown == _file_lines("std_srvs/srv/Trigger")
    bare = ros2_here(capsys, "interface", "show", "--no-comments", "std_srvs/srv/Trigger").stdout.splitlines()
    assert bare == ["---", "bool success", "string message"]


def test_interface_list_names_every_installed_message(capsys):
    out = ros2_here(capsys, "interface", "list", "-m").stdout.splitlines()
    assert out[0] == "Messages:"
    expected = sorted(f"{pkg.parent.name}/msg/{f.stem}" for pkg in SHARE.glob("*/msg") for f in pkg.glob("*.msg"))
    assert [line.strip() for line in out[1:]] == expected


@pytest.mark.parametrize(
    "type_name, message",
    [
        ("nope/msg/X", "Unknown package 'nope'"),
        ("std_msgs/msg/Nope", f"Could not find the interface '{SHARE / 'std_msgs' / 'msg' / 'Nope.msg'}'"),
        ("std_msgs/String", "Invalid name 'std_msgs/String'. Expected three parts separated by '/'"),
    ],
)
def test_interface_show_names_what_it_cannot_find(capsys, type_name, message):
    out = ros2_here(capsys, "interface", "show", type_name)
    assert (out.returncode, out.stderr.strip(), out.stdout) == (1, message, "")


def _odometry() -> Odometry:
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 12, 300_000_000, "world"
    msg.child_frame_id = "base_link"
    msg.pose.pose.position.x, msg.pose.pose.position.y = 0.1 + 0.2, -1e-17
    msg.pose.pose.orientation.w = 1.0
    msg.pose.covariance[0], msg.pose.covariance[35] = 1.0 / 3.0, 2.5e-7
    msg.twist.twist.linear.z = float("inf")
    return msg


def test_echo_yaml_is_ros2clis_layout_and_parses_back_to_the_values():
    msg = _odometry()
    text = message_to_yaml(msg)
    assert text.startswith(
        "header:\n  stamp:\n    sec: 12\n    nanosec: 300000000\n  frame_id: world\nchild_frame_id: base_link\n"
    )
    assert "  covariance:\n  - 0.3333333333333333\n  - 0.0\n" in text
    back = yaml.safe_load(text)
    assert back["pose"]["pose"]["position"] == {"x": 0.1 + 0.2, "y": -1e-17, "z": 0.0}
    assert back["pose"]["covariance"] == list(msg.pose.covariance)
    assert back["twist"]["twist"]["linear"]["z"] == float("inf")


def test_echo_yaml_truncates_and_abbreviates_as_ros2cli():
    assert yaml.safe_load(message_to_yaml(String(data="abcdef"), truncate_length=3)) == {"data": "abc..."}
    assert yaml.safe_load(message_to_yaml(String(data="abcdef"), no_str=True)) == {"data": "<string length: <6>>"}
    cov = yaml.safe_load(message_to_yaml(_odometry(), truncate_length=2))["pose"]["covariance"]
    assert cov == [1.0 / 3.0, 0.0, "..."]
    short = yaml.safe_load(message_to_yaml(_odometry(), no_arr=True))
    assert short["pose"]["covariance"] == "<array type: double[36]>"


def test_hz_statistics_are_ros2clis():
    stats = HzStats(window=3)
    for t_ns in (0, 100_000_000, 210_000_000, 300_000_000, 400_000_000):
        stats.add(t_ns)
    rate, low, high, std, n = stats.stats() or (0, 0, 0, 0, 0)
    intervals = np.array([0.11, 0.09, 0.1])  # the last three
    assert (n, low, high) == (3, 90_000_000 * 1e-9, 110_000_000 * 1e-9)
    assert rate == pytest.approx(1 / intervals.mean(), rel=1e-12) and std == pytest.approx(intervals.std(), rel=1e-9)
    assert stats.report() == "average rate: 10.000\n\tmin: 0.090s max: 0.110s std dev: 0.00816s window: 3"
    assert HzStats().report() is None


def test_the_qos_follows_the_publishers_as_ros2clis():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    class Endpoint:
        def __init__(self, reliability: ReliabilityPolicy, durability: DurabilityPolicy) -> None:
            self.qos_profile = QoSProfile(depth=1, reliability=reliability, durability=durability)

    latched = Endpoint(ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
    volatile = Endpoint(ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)
    one = choose_qos([latched])
    assert (one.reliability, one.durability) == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
    mixed = choose_qos([latched, volatile])
    assert (mixed.reliability, mixed.durability) == (ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)
    assert choose_qos([]).reliability == ReliabilityPolicy.BEST_EFFORT


def test_param_labels_and_dump_nesting_are_ros2clis():
    assert get_label(ParameterValue(type=3, double_value=1.0)) == ("Double value is:", 1.0)
    label, value = get_label(ParameterValue(type=8, double_array_value=[1.5, 5.0]))
    assert (label, value) == ("Double values are:", array.array("d", [1.5, 5.0]))
    assert get_label(ParameterValue(type=0)) == ("Parameter not set.", None)
    flat = {"dt": 0.1, "mpc.horizon": 20, "mpc.q_position": [1.5, 5.0, 5.0], "a.b.c": "x"}
    assert nest_parameters(flat) == {
        "dt": 0.1,
        "mpc": {"horizon": 20, "q_position": [1.5, 5.0, 5.0]},
        "a": {"b": {"c": "x"}},
    }


def test_bag_info_numbers_are_rosbag2s():
    assert [format_size(n) for n in (0, 1023, 1024, 1536, 5 * 2**20)] == [
        "0 B",
        "1023 B",
        "1.0 KiB",
        "1.5 KiB",
        "5.0 MiB",
    ]
    assert format_time_point(89_900_000_000).endswith(".900000000 (89.900000000)")


def test_ros2_bag_info_prints_rosbag2s_layout(tmp_path):
    bag = tmp_path / "b.mcap"
    data = serialize_message(String(data="x"))
    with McapRecorder(bag) as rec:
        rec.add_topic("/z", "std_msgs/msg/String", offered_qos_yaml([OfferedQos()]))
        rec.add_topic("/a", "std_msgs/msg/String")
        for k in range(3):
            rec.write("/z", 1_000_000_000 + k * 250_000_000, data)
    out = ros2("bag", "info", str(bag), env=dict(os.environ, TZ="UTC"))
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n") == [
        "",
        "Files:             b.mcap",
        f"Bag size:          {format_size(bag.stat().st_size)}",
        "Storage id:        mcap",
        "ROS Distro:        unknown",
        "Duration:          0.500000000s",
        "Start:             Jan  1 1970 00:00:01.000000000 (1.000000000)",
        "End:               Jan  1 1970 00:00:01.500000000 (1.500000000)",
        "Messages:          3",
        "Topic information: Topic: /a | Type: std_msgs/msg/String | Count: 0 | Serialization Format: cdr",
        "                   Topic: /z | Type: std_msgs/msg/String | Count: 3 | Serialization Format: cdr",
        "Service:           0",
        "Service information: ",
        "",
        "",
    ]


def test_a_real_ros2cli_takes_over_the_whole_command_line(tmp_path):
    fake = tmp_path / "ros2cli"
    fake.mkdir()
    (fake / "__init__.py").write_text("")
    (fake / "cli.py").write_text(
        "import sys\n\ndef main(*, script_name='ros2', argv=None, description=None, extension=None):\n"
        "    print('real ros2cli', sys.argv[1:] if argv is None else argv)\n    return 7\n"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")]))
    out = ros2("param", "set", "/nnmpc_controller", "mpc.q_velocity", "1.0", env=env)
    assert (out.returncode, out.stdout) == (
        7,
        "real ros2cli ['param', 'set', '/nnmpc_controller', 'mpc.q_velocity', '1.0']\n",
    )
    assert ros2("run", "quad_sim", "node", env=env).stdout.startswith("real ros2cli ['run', 'quad_sim', 'node']")


def test_a_missing_bag_is_named_by_both_bag_info_commands(tmp_path, capsys):
    from nnmpc_controller.tools.cli import main as nnmpc_main

    missing = tmp_path / "missing.mcap"
    with pytest.raises(SystemExit) as usage:
        main(["bag", "info", str(missing)])
    assert usage.value.code == 2  # argparse's, as ros2 bag info reports a path that does not exist
    err = capsys.readouterr().err
    assert err.splitlines()[-1] == f"ros2 bag info: error: argument bag_path: Bag path '{missing}' does not exist!"
    assert nnmpc_main(["bag", "info", str(missing)]) == 1
    assert capsys.readouterr().err == f"nnmpc bag info: {missing}: no such bag file\n"
    (tmp_path / "text.mcap").write_text("not a bag")
    result = ros2_here(capsys, "bag", "info", str(tmp_path / "text.mcap"))
    assert (result.returncode, result.stderr) == (1, f"{tmp_path / 'text.mcap'}: not an MCAP file (bad magic)\n")


HUNG_TEARDOWN = """
import ctypes
from nnmpc_controller.tools.ros2cli_compat import graph

graph.TEARDOWN_LIMIT_S = 1.0
with graph.Graph(spin_time=0.1) as g:
    print("answered", flush=True)
    g.node.destroy_node = lambda: ctypes.PyDLL(None).sleep(60)  # a DDS teardown that hangs holding the GIL
"""


def test_a_command_whose_teardown_hangs_holding_the_gil_still_ends_with_its_output_out():
    """The verbs' node is destroyed under the teardown backstop: a hang there (seen once: ``topic info``
    spinning in Fast DDS for 10 minutes with the GIL held) ends the command, status 1, the tracebacks on
    stderr naming where it hung."""
    from quad_common.ros_support import teardown_hung

    out = subprocess.run([sys.executable, "-c", HUNG_TEARDOWN], capture_output=True, text=True, timeout=60)
    assert out.returncode == 1, out.stderr
    assert out.stdout == "answered\n"
    assert teardown_hung(out.stderr) and "in __exit__" in out.stderr, out.stderr


HUNG_COMMAND = """
import ctypes, sys
from nnmpc_controller.tools.ros2cli_compat import graph, main

graph.TEARDOWN_LIMIT_S = 1.0
graph.Graph.close = lambda self: ctypes.PyDLL(None).sleep(60)  # Fast DDS's teardown hanging with the GIL held
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize(
    ("argv", "status", "stdout", "stderr"),
    [
        (["topic", "list", "--spin-time", "0.3"], 0, "/parameter_events\n", ""),  # and /rosout, once seen
        (["topic", "info", "/no/such/topic", "--spin-time", "0.3"], 1, "", "Unknown topic '/no/such/topic'\n"),
    ],
)
def test_a_command_whose_teardown_hangs_ends_with_its_own_status_and_output(argv, status, stdout, stderr):
    """Through main(): the verb's output and status are settled before its node's teardown, which then runs
    under a traceback dump (faulthandler) and an exit with that status (a POSIX timer calling libc's _exit),
    both without the GIL; without them this command would sleep for a minute."""
    from quad_common.ros_support import teardown_hung

    out = subprocess.run([sys.executable, "-c", HUNG_COMMAND, *argv], capture_output=True, text=True, timeout=50)
    assert out.returncode == status, out.stderr
    assert out.stdout.startswith(stdout) and (stdout or not out.stdout), out.stdout
    assert out.stderr.startswith(stderr) and teardown_hung(out.stderr), out.stderr
    assert "in finish" in out.stderr  # where it hung: the deferred teardown


def test_the_exit_timer_ends_a_process_holding_the_gil_with_the_status_asked_for_and_disarms():
    script = (
        "import ctypes, sys\nfrom quad_common.ros_support import exit_timer\n"
        "disarm = exit_timer(0.3, 1)\ndisarm()\n"  # disarmed: it never fires
        "assert exit_timer(0.5, int(sys.argv[1])) is not None\nctypes.PyDLL(None).sleep(30)\n"
    )
    for status in (0, 7):
        out = subprocess.run([sys.executable, "-c", script, str(status)], capture_output=True, text=True, timeout=20)
        assert out.returncode == status, out.stderr
