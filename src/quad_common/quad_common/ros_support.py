"""Small rclpy helpers shared by the project's nodes (imported lazily: the rest of quad_common never loads rclpy).

- :func:`apply_ros_env_defaults` keeps DDS discovery on loopback unless the
  user chose otherwise: every entry point calls it before ``rclpy.init``.
- :func:`declare` declares a parameter with a descriptor (and range for numbers).
- :func:`run_node` is the shared ``main`` body: start-up errors end the
  process with a message naming the problem and exit status 2.
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable
from typing import Any

from quad_common.errors import StartupError

__all__ = ["StartupError", "apply_ros_env_defaults", "declare", "graph_qos", "run_node", "single_threaded_blas"]

# Reliable, and deep enough that a lagging subscriber (the recorder on a busy
# 2-core machine, with lockstep running faster than real time) loses nothing.
GRAPH_QOS_DEPTH = 1000


def apply_ros_env_defaults() -> None:
    """Loopback-only discovery and the ament prefix of this environment, unless the user set them."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    prefix = sys.prefix
    ament = os.environ.get("AMENT_PREFIX_PATH", "")
    if prefix not in ament.split(os.pathsep) and os.path.isdir(os.path.join(prefix, "share", "ament_index")):
        os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(p for p in (ament, prefix) if p)


def graph_qos(latched: bool = False) -> Any:
    """QoS of every topic of the flight graph: reliable, keep last GRAPH_QOS_DEPTH.

    Volatile, except with ``latched`` (the reference horizon): transient local,
    so a subscription that matches its publisher late still gets the samples
    it missed. Discovery under CPU load can match the controller to traj_gen
    after tick 0's reference went out; volatile, that reference was lost.
    A latched subscription needs a latched publisher (DDS: a volatile offer
    cannot serve a transient-local request).
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    durability = DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
    return QoSProfile(depth=GRAPH_QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE, durability=durability)


def declare(
    node: Any,
    name: str,
    default: Any,
    description: str,
    *,
    low: float | None = None,
    high: float | None = None,
    read_only: bool = False,
) -> Any:
    """Declare ``name`` with a ParameterDescriptor; numbers get a range. Returns the value.

    Raises:
        StartupError: the value given at start-up has the wrong type or is out of range.
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if low is not None and high is not None:
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
        elif isinstance(default, float):
            descriptor.floating_point_range = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
    try:
        return node.declare_parameter(name, default, descriptor).value
    except InvalidParameterValueException as exc:
        raise StartupError(f"parameter '{name}': value out of range [{low}, {high}] ({exc})") from exc
    except InvalidParameterTypeException as exc:
        raise StartupError(f"parameter '{name}' must be of type {type(default).__name__} ({exc})") from exc


def _spin_interruptibly(node: Any) -> None:
    """Spin in short waits so a signal is acted on within 0.1 s even when no message comes."""
    import rclpy

    while rclpy.ok():
        rclpy.spin_once(node, timeout_sec=0.1)


_SIGNALLED: list[int] = []  # the stop signals received (run_node: an error raised after one is the stop itself)


def _raise_keyboard_interrupt(signum: int, frame: object) -> None:
    _SIGNALLED.append(signum)
    raise KeyboardInterrupt(f"signal {signum}")


def single_threaded_blas() -> None:
    """One BLAS thread in this process: a 10 Hz loop of small matrices gains nothing from
    more, and on a loaded machine spinning BLAS threads made a 5 ms tick take 400 ms."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - a requirement; without it the default threading stays
        return
    threadpool_limits(limits=1, user_api="blas")


def run_node(
    make_node: Callable[[], Any], *, args: list[str] | None = None, spin: Callable[[Any], None] | None = None
) -> int:
    """Init rclpy, build the node, spin it, shut down cleanly. Returns the exit status.

    SIGINT and SIGTERM end the spin normally (exit 0). A start-up error (bad
    parameter) is printed naming the parameter, exit 2; an error while running
    is printed with its cause, exit 1.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    apply_ros_env_defaults()
    single_threaded_blas()
    # Our own handlers: SIGINT/SIGTERM raise KeyboardInterrupt, so the node can
    # still log and finalise (rclpy's handler would invalidate the context first).
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    # Explicit for SIGINT too: a process started in the background by a shell
    # inherits SIGINT as ignored, and Python then installs no handler of its own.
    signal.signal(signal.SIGINT, _raise_keyboard_interrupt)
    signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
    node = None
    status = 0
    try:
        try:
            node = make_node()
        except (StartupError, ValueError) as exc:
            print(f"[ERROR] cannot start: {exc}", file=sys.stderr, flush=True)
            return 2
        (spin or _spin_interruptibly)(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:
        if not _SIGNALLED:
            print(f"[ERROR] {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
            status = 1
        # else: the KeyboardInterrupt of a stop signal raised inside a pybind11 call comes out as this
        # exception ("Unable to convert call argument '0' to Python object", seen once on the CI machine
        # at Ctrl-C): the stop was asked for, so it is a clean stop
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return status
