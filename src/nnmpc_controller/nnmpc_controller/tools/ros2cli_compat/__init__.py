"""The ``ros2`` command for machines without ros2cli (it is not on PyPI): the verbs a ROS 2 user types daily.

``run`` and ``pkg executables`` (:mod:`.run`), ``topic list|info|echo|hz`` (:mod:`.topic`), ``node
list|info`` (:mod:`.node`), ``param list|get|set|dump|describe`` (:mod:`.param`), ``bag info``
(:mod:`.bag`) and ``interface show|list`` (:mod:`.interface`), in ros2cli's command shapes and output,
on rclpy and the generated message classes. Where a real ros2cli is installed (a ROS 2 install, the
Docker image: the module ``ros2cli`` is importable), :func:`main` hands the whole command line to
``ros2cli.cli:main`` first, so nothing here shadows it.

Errors are ros2cli's kind: a message on stderr ("Node not found", "Unknown topic '/x'") and exit status
1, never a traceback; a bad command line is argparse's (exit 2); Ctrl-C ends ``echo``/``hz`` with 130 (ros2cli:
2), a closed pipe with 141.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
from collections.abc import Callable
from typing import Any

from nnmpc_controller.errors import NnmpcError
from nnmpc_controller.tools.ros2cli_compat import bag, interface, node, param, run, topic
from nnmpc_controller.tools.ros2cli_compat.graph import DEFAULT_SPIN_TIME, deferred_teardown
from quad_common.ros_support import apply_ros_env_defaults

__all__ = ["build_parser", "main", "real_ros2cli"]

_EPILOG = """examples:
  ros2 topic list -t
  ros2 topic echo /quad/odom --once
  ros2 topic hz /quad/odom
  ros2 node info /nnmpc_controller
  ros2 param set /nnmpc_controller mpc.q_velocity 1.0
  ros2 param dump /nnmpc_controller > controller.yaml
  ros2 bag info bags/demo.mcap
  ros2 interface show nav_msgs/msg/Odometry
  ros2 run quad_sim node --ros-args -p mode:=realtime"""


def real_ros2cli() -> Callable[..., Any] | None:
    """``ros2cli.cli.main`` when ros2cli is importable (a real ROS 2 install), else None."""
    if importlib.util.find_spec("ros2cli") is None:
        return None
    from ros2cli.cli import main as ros2cli_main

    return ros2cli_main


def build_parser() -> argparse.ArgumentParser:
    """The ``ros2`` parser with every verb this package implements."""
    parser = argparse.ArgumentParser(
        prog="ros2",
        description="ros2 is an extensible command-line tool for ROS 2 (this project's subset, on rclpy).",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    spin = argparse.ArgumentParser(add_help=False)
    spin.add_argument(
        "--spin-time",
        type=float,
        default=DEFAULT_SPIN_TIME,
        help=f"longest wait in seconds for discovery (default {DEFAULT_SPIN_TIME:g}; returns once what was asked is seen)",
    )
    verbs = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    bag.add_parser(verbs)
    interface.add_parser(verbs)
    node.add_parser(verbs, spin)
    param.add_parser(verbs, spin)
    run.add_parser(verbs)
    topic.add_parser(verbs, spin)
    return parser


def main(argv: list[str] | None = None) -> int | str | None:
    """Run one ``ros2`` command line; its exit status for ``sys.exit`` (a real ros2cli's, where there is one:
    it returns an int, None, or its error message)."""
    ros2cli_main = real_ros2cli()
    if ros2cli_main is not None:
        return ros2cli_main() if argv is None else ros2cli_main(argv=argv)
    apply_ros_env_defaults()  # before anything starts rclpy, and for what ``ros2 run`` starts
    args = build_parser().parse_args(argv)
    with deferred_teardown() as finish:  # the graph's node is torn down after the status is known
        status = _run(args)
        finish(status)
    return status


def _run(args: argparse.Namespace) -> int:
    try:
        return int(args.func(args))
    except NnmpcError as exc:
        sys.stdout.flush()
        print(exc, file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # ``ros2 topic echo /x | head``: the reader is gone; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
