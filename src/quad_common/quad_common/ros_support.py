"""Small rclpy helpers shared by the project's nodes (imported lazily: the rest of quad_common never loads rclpy).

- :func:`apply_ros_env_defaults` keeps DDS discovery on loopback (and quick) unless
  the user chose otherwise: every entry point calls it before ``rclpy.init``.
- :func:`declare` declares a parameter with a descriptor (and range for numbers).
- :func:`run_node` is the shared ``main`` body: start-up errors end the
  process with a message naming the problem and exit status 2.
"""

from __future__ import annotations

import inspect
import io
import math
import os
import re
import signal
import sys
from collections.abc import Callable
from contextlib import nullcontext
from typing import Any, NoReturn

from quad_common.errors import StartupError

__all__ = [
    "LogThrottle",
    "StartupError",
    "apply_ros_env_defaults",
    "arm_teardown_backstop",
    "cancel_teardown_backstop",
    "close_node",
    "declare",
    "dump_tracebacks_later",
    "exit_now",
    "exit_timer",
    "freeze_heap",
    "graph_qos",
    "init_node_process",
    "latest_qos",
    "no_qos_events",
    "run_node",
    "single_threaded_blas",
    "spin_node",
    "stop_on_signal",
    "subscribed_by",
    "teardown_hung",
    "with_message_info",
]

# Reliable, and deep enough that a lagging subscriber (the recorder on a busy
# 2-core machine, with lockstep running faster than real time) loses nothing.
GRAPH_QOS_DEPTH = 1000


FAST_DISCOVERY_PROFILE = os.path.join(os.path.dirname(__file__), "dds", "fast_discovery.xml")
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def latest_qos(latched: bool = False) -> Any:
    """:func:`graph_qos` but keep last 1: for a subscriber that acts on the newest sample only (the
    controller's odometry and reference, traj_gen's clock).

    In lockstep nothing is lost: the sim sends a tick's clock and odometry only once the last tick's command
    is in, so such a reader never holds two unread samples. In realtime a subscriber that falls behind skips
    to the newest sample instead of working through a queue of stale ones, which it never catches up on (a
    controller ticking on odometry hundreds of ms old, while its watchdog on the newer ``/clock`` calls the
    odometry lost). The recorder and the sim's command reader keep :data:`GRAPH_QOS_DEPTH`: they must see
    every sample. The depth is the reader's own; it does not enter DDS's QoS matching.
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    durability = DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=durability)


def apply_ros_env_defaults() -> None:
    """Loopback-only discovery, quick participant announcements and this environment's ament prefix,
    unless the user set them.

    The announcements are :data:`FAST_DISCOVERY_PROFILE` (``dds/fast_discovery.xml``): Fast DDS's own
    default re-announces a participant only every 3 s after its first half second, so a node that starts
    late was found up to 3 s late. A profile file the user names (either variable) is left alone.
    """
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if not any(os.environ.get(name) for name in PROFILE_VARIABLES):
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = FAST_DISCOVERY_PROFILE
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


def freeze_heap() -> int:
    """Collect once, then move every object alive to the garbage collector's permanent generation
    (``gc.freeze``), so that no later collection traverses the start-up heap (rclpy, numpy, torch, the node's
    own state): a node's loop then allocates only short-lived objects. Returns the number of objects frozen.

    Called once a node is built and before it spins. Without it Python's full collection, which runs whenever
    the objects that survived two collections have grown by a quarter, traversed the whole heap: 26.6 ms in a
    controller node's process (57 k objects; after the freeze 0.00 ms) on the project's 2-core machine, a late
    tick at 100 Hz wherever it fell. Frozen objects are never freed by the collector; they live as long as the process does anyway.
    """
    import gc

    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def spin_node(node: Any, timeout_sec: float = 0.1, *, events: bool = False) -> None:
    """Spin ``node`` on an executor of its own until rclpy shuts down, in short waits so that a signal is acted
    on within ``timeout_sec`` even when no message comes.

    One executor for the node's whole life, not ``rclpy.spin_once(node)`` in a loop: that adds the node to
    the global executor and removes it again at every call, and each of the two wakes the executor, so every
    callback cost a rebuilt wait set and an extra pass, and one wait never served two ready callbacks (a message's
    round trip between two nodes: 0.20 ms with it, 0.18 ms without, the means of three runs of 1500).
    The heap built until then is frozen (:func:`freeze_heap`).

    ``events``: rclpy's EventsExecutor (C++, ``rclpy.experimental``) instead of the Python
    SingleThreadedExecutor, which rebuilds its wait set in Python at every wait: in a realtime 100 Hz flight
    the controller's process then used 4.4-5.0 ms of CPU a tick instead of 5.3-6.0, traj_gen's 1.2-1.4
    instead of 1.6-1.8, the recorder's (its callbacks through :func:`with_message_info`) 1.1-1.5 instead of
    2.7-3.0 (README, Results). A stop signal then sets a flag (:class:`stop_on_signal`), the loop ends
    within one ``timeout_sec``, and KeyboardInterrupt is raised here after the spin, as it would be from a
    callback: raised inside one, the EventsExecutor logs it as a FATAL exception in that callback. An
    exception of a callback's own is logged so too (with its traceback) and then propagates out of the spin
    as from the Python executor.
    """
    import rclpy

    executor = _executor(node, events)
    executor.add_node(node)
    freeze_heap()
    with stop_on_signal(executor) if events else nullcontext([]) as stop:
        try:
            while rclpy.ok(context=node.context) and not stop:
                executor.spin_once(timeout_sec=timeout_sec)
        finally:
            executor.remove_node(node)
            executor.shutdown(timeout_sec=0)


class stop_on_signal:  # lower case: used as a function, ``with stop_on_signal(executor) as stop:``
    """SIGINT and SIGTERM, while inside, append the signal to ``stop`` (the list ``as`` gives) instead of raising
    in whatever callback runs; the loop inside ends when it sees ``stop``, and KeyboardInterrupt is raised at the
    ``with``'s end, as a stop signal raises it in a Python loop. For rclpy's EventsExecutor, which logs a
    KeyboardInterrupt raised inside a callback as a FATAL exception of that callback. Python runs the handler
    when the main thread next runs Python code (a callback, or ``spin_once`` returning at its timeout at the
    latest), so the loop stops within one ``spin_once`` timeout. The handler also calls ``executor.wake()``,
    which ends the Python executor's wait at once and on the EventsExecutor only queues a pass over the nodes'
    entities. The handlers before are back afterwards."""

    def __init__(self, executor: Any) -> None:
        self._executor = executor
        self.stop: list[int] = []
        self._previous: dict[int, Any] = {}

    def _request_stop(self, signum: int, frame: object) -> None:
        _SIGNALLED.append(signum)
        self.stop.append(signum)
        self._executor.wake()

    def __enter__(self) -> list[int]:
        self._previous = {sig: signal.signal(sig, self._request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
        return self.stop

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        if self.stop and exc_type is None:
            raise KeyboardInterrupt(f"signal {self.stop[0]}")


class _WithMessageInfo:
    """A subscription callback ``fn(msg, info)`` that either executor calls right (see :func:`with_message_info`)."""

    __slots__ = ("__signature__", "_fn")

    def __init__(self, fn: Callable[[Any, Any], Any]) -> None:
        self._fn = fn
        # What rclpy's Subscription reads to choose "message and info" (it binds one argument, then two).
        self.__signature__ = inspect.Signature(
            [inspect.Parameter(name, inspect.Parameter.POSITIONAL_ONLY) for name in ("msg", "info")]
        )

    def __call__(self, *args: Any) -> Any:
        if len(args) == 1:  # the EventsExecutor: one (msg, info) tuple
            msg, info = args[0]
            return self._fn(msg, info)
        return self._fn(*args)


def with_message_info(fn: Callable[[Any, Any], Any]) -> Callable[..., Any]:
    """``fn(msg, info)`` as a subscription callback that gets the message info under either executor.

    rclpy gives a callback that binds two arguments the message and its info (a dict: source and received
    timestamps, sequence numbers). The Python executors call it with both (``callback(msg, info)``); the
    pinned rclpy's EventsExecutor calls it with the one tuple ``(msg, info)``, so a plain two-argument
    callback fails there (``SystemError: null argument to internal routine`` out of ``spin_once``). This
    callable says (msg, info) to rclpy's signature check and takes either call.
    """
    return _WithMessageInfo(fn)


def _executor(node: Any, events: bool) -> Any:
    if events:
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=node.context)
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor(context=node.context)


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

    init_node_process(args)
    node = None
    status = 0
    try:
        try:
            node = make_node()
        except (StartupError, ValueError) as exc:
            print(f"[ERROR] cannot start: {exc}", file=sys.stderr, flush=True)
            return 2
        (spin or spin_node)(node)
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
        watchdog: list[Any] = []
        if node is not None:
            close_node(node, on_closed=lambda: watchdog.append(_teardown_watchdog(status)))
        rclpy.try_shutdown()
        for timer in watchdog:
            timer.cancel()
    return status


TEARDOWN_LIMIT_S = 3.0  # wall s for destroy_node and rclpy's shutdown, once a node has closed and its acks came


def _teardown_watchdog(status: int) -> Any:
    """End the process with ``status`` if DDS's teardown outlasts :data:`ACK_WAIT_S` + :data:`TEARDOWN_LIMIT_S`.

    Started once the node's own ``close`` has returned: its work is done (the bag finished, the last messages
    sent). Fast DDS's participant teardown once outlasted the launcher's 10 s stop on the CI machine (traj_gen,
    killed with SIGKILL, and the flight reported failed with nothing lost); then the process says so and exits.
    That timer is a Python thread, which cannot run while the hang holds the GIL (seen too: rclpy's
    ``destroy_node`` spinning inside Fast DDS); :func:`arm_teardown_backstop` then ends the process
    :data:`TEARDOWN_BACKSTOP_S` later. Returns the started timer, whose ``cancel`` (called by :func:`run_node`
    once the teardown is done) stops both.
    """
    import threading

    limit = ACK_WAIT_S + TEARDOWN_LIMIT_S

    def hung() -> None:
        print(
            f"[WARN] rclpy's teardown did not end within {limit:g} s of the node's close; exiting (its work was done)",
            file=sys.stderr,
            flush=True,
        )
        exit_now(status)

    class Watchdog(threading.Timer):
        def cancel(self) -> None:
            super().cancel()
            cancel_teardown_backstop()

    timer = Watchdog(limit, hung)
    timer.daemon = True
    arm_teardown_backstop(limit + TEARDOWN_BACKSTOP_S)
    timer.start()
    return timer


TEARDOWN_BACKSTOP_S = 2.0  # wall s after the teardown watchdog, for the backstop that needs no GIL
TEARDOWN_HUNG_MARK = re.compile(r"^Timeout \(\d+:\d\d:\d\d(\.\d+)?\)!$", re.MULTILINE)  # faulthandler's first line


def arm_teardown_backstop(limit_s: float) -> bool:
    """End this process with status 1 if it is still running ``limit_s`` from now, every thread's traceback
    first on stderr (under a line :data:`TEARDOWN_HUNG_MARK` matches), until :func:`cancel_teardown_backstop`.

    For the teardown of a node whose work is done (``destroy_node``, rclpy's shutdown): a hang there in Fast
    DDS was seen to hold the GIL (75 % CPU for 10 minutes, in a ``ros2`` command), where no Python thread can
    run and only SIGKILL ended the process. :func:`faulthandler.dump_traceback_later`'s watchdog is a C
    thread and needs no GIL. One per process (it replaces any earlier one). Returns False, arming nothing,
    where stderr is no file (a test's captured stream).
    """
    import faulthandler

    try:
        faulthandler.dump_traceback_later(limit_s, exit=True, file=sys.stderr)
    except (AttributeError, OSError, ValueError, io.UnsupportedOperation):
        return False
    return True


def exit_timer(limit_s: float, status: int) -> Callable[[], None] | None:
    """End this process with exactly ``status`` ``limit_s`` from now, even while the GIL is held; returns the
    function that disarms it, or None where it cannot be armed (then nothing is).

    A POSIX timer (``timer_create``, ``SIGEV_THREAD``) whose notify function is libc's ``_exit`` itself: the
    timer's value is passed to it as the status, in a thread of glibc's that runs no Python. Used after
    :func:`dump_tracebacks_later` where the status is known (a ``ros2`` verb's), in place of
    :func:`arm_teardown_backstop`, whose exit is always 1. Output still buffered is lost, so flush first.
    """
    import ctypes

    class Sigevent(ctypes.Structure):  # struct sigevent on Linux (64 bytes)
        _fields_ = [
            ("value", ctypes.c_void_p),
            ("signo", ctypes.c_int),
            ("notify", ctypes.c_int),
            ("function", ctypes.c_void_p),
            ("attributes", ctypes.c_void_p),
            ("pad", ctypes.c_byte * 32),
        ]

    class Timespec(ctypes.Structure):
        _fields_ = [("sec", ctypes.c_long), ("nsec", ctypes.c_long)]

    class Itimerspec(ctypes.Structure):
        _fields_ = [("interval", Timespec), ("value", Timespec)]

    try:
        libc = ctypes.CDLL(None)
        event = Sigevent(
            value=status, notify=2, function=ctypes.cast(libc._exit, ctypes.c_void_p).value
        )  # SIGEV_THREAD
        timer = ctypes.c_void_p()
        if libc.timer_create(1, ctypes.byref(event), ctypes.byref(timer)) != 0:  # CLOCK_MONOTONIC
            return None
        whole = int(limit_s)
        when = Itimerspec(Timespec(0, 0), Timespec(whole, int((limit_s - whole) * 1e9)))
        if libc.timer_settime(timer, 0, ctypes.byref(when), None) != 0:
            libc.timer_delete(timer)
            return None
    except (AttributeError, OSError, TypeError):  # not Linux's libc
        return None
    return lambda: libc.timer_delete(timer)


def dump_tracebacks_later(limit_s: float) -> bool:
    """Every thread's traceback on stderr if this process is still running ``limit_s`` from now (under a line
    :data:`TEARDOWN_HUNG_MARK` matches), without ending it; disarmed by :func:`cancel_teardown_backstop`.
    False, arming nothing, where stderr is no file."""
    import faulthandler

    try:
        faulthandler.dump_traceback_later(limit_s, exit=False, file=sys.stderr)
    except (AttributeError, OSError, ValueError, io.UnsupportedOperation):
        return False
    return True


def cancel_teardown_backstop() -> None:
    """Disarm :func:`arm_teardown_backstop` (nothing if it is not armed)."""
    import faulthandler

    faulthandler.cancel_dump_traceback_later()


def teardown_hung(log_text: str) -> bool:
    """Whether a process's output (its log) shows :func:`arm_teardown_backstop` ending it."""
    return TEARDOWN_HUNG_MARK.search(log_text) is not None


def init_node_process(args: list[str] | None = None) -> None:
    """What every node process does before its first node: loopback DDS, one BLAS thread, ``rclpy.init``
    with our stop handlers (SIGINT and SIGTERM raise KeyboardInterrupt, so a node can still log and
    finalise: rclpy's handler would invalidate the context first)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    apply_ros_env_defaults()
    single_threaded_blas()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    # Explicit for SIGINT too: a process started in the background by a shell
    # inherits SIGINT as ignored, and Python then installs no handler of its own.
    signal.signal(signal.SIGINT, _raise_keyboard_interrupt)
    signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)


def no_qos_events(publisher: bool) -> Any:
    """Event callbacks for a publisher (or subscription) that create no QoS event handlers at all.

    rclpy's defaults give every publisher and subscription two (incompatible QoS, incompatible type), and the
    Python executor visits each at every wait: with a dozen subscriptions, 200 against 100 us of executor
    work a message (measured on the project's 2-core machine). The graph's own endpoints have matching QoS
    by construction, and the other side of a mismatch (a user's node, ``ros2 topic echo``) keeps rclpy's
    defaults and says so; the recorder also checks each new publisher itself (``RecorderNode``).
    """
    from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks

    kind = PublisherEventCallbacks if publisher else SubscriptionEventCallbacks
    return kind(use_default_callbacks=False)


class LogThrottle:
    """At most one message per key every ``period_s`` of wall time, decided before rclpy's logger is called.

    rclpy's own ``throttle_duration_sec`` finds its caller first (``inspect``, which reads the source file's
    lines) and only then drops the message: 0.7-1.4 ms a call on the project's 2-core machine, throttled or
    not, an eighth of a 100 Hz tick, paid on every tick of a fault (a controller commanding hover, or one
    that fell behind and sees odometry 2 ticks apart). ``throttle("key", 5.0)`` is True when a message may go.
    """

    def __init__(self, clock: Callable[[], float] | None = None) -> None:
        import time

        self._clock = clock or time.monotonic
        self._next: dict[str, float] = {}

    def __call__(self, key: str, period_s: float) -> bool:
        now = self._clock()
        if now < self._next.get(key, -math.inf):
            return False
        self._next[key] = now + period_s
        return True


def subscribed_by(node: Any, topic: str, name: str) -> bool:
    """Whether ``node``'s view of the graph shows a subscription to ``topic`` made by the node ``name``."""
    return any(info.node_name == name for info in node.get_subscriptions_info_by_topic(topic))


def close_node(node: Any, on_closed: Callable[[], None] | None = None) -> None:
    """The end of a node: its own ``close`` (if any), then ``on_closed``, its last messages acknowledged (at
    most :data:`ACK_WAIT_S`), then ``destroy_node``."""
    close = getattr(node, "close", None)
    if close is not None:
        close()
    if on_closed is not None:
        on_closed()
    _wait_for_acks(node, ACK_WAIT_S)
    node.destroy_node()


ACK_WAIT_S = 1.0  # wall s, all publishers together, for the last messages to be acknowledged at the end


def _wait_for_acks(node: Any, budget_s: float) -> None:
    """Until every reliable publisher's messages are acknowledged by their readers, at most ``budget_s``.

    A node that ends its process at once (:func:`exit_now`) would otherwise take what a lagging reader
    (the recorder, catching up in realtime at 100 Hz) has not yet received with it: the sim's last status
    was lost that way.
    """
    import time

    from rclpy.duration import Duration

    deadline = time.monotonic() + budget_s
    for pub in list(getattr(node, "publishers", ())):
        left = deadline - time.monotonic()
        if left <= 0:
            return
        try:
            pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
        except Exception:  # a publisher already gone, or a context shut down by the stop: nothing to wait for
            continue
        except KeyboardInterrupt:  # a second stop signal: stop waiting, finish the shutdown
            return


def exit_now(status: int) -> NoReturn:
    """End a node's process with ``status`` once it has closed: output flushed, no interpreter teardown.

    A node's work is done when :func:`run_node` returns (its node closed, rclpy shut down, the bag
    finished), but the interpreter's teardown of torch, numpy and rclpy took 0.2-0.3 s per process on the
    project's 2-core machine, and a flight waits for it twice (publishers, then the recorder). Python's
    and C's buffered output is flushed first, so no log line is lost.
    """
    import ctypes

    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed or broken pipe: nothing more can be written anyway
            pass
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # not a C library with fflush: Python's own streams are flushed
        pass
    os._exit(status)
