"""The ``ros2`` verbs' own place in the ROS graph: a hidden node that joins fresh and waits for discovery.

ros2cli without its daemon (``DirectNode``) creates a node, spins a fixed 0.5 s and then asks the graph.
A process that joins fresh on a loaded machine sees the other participants one by one: measured here with
five nodes and two busy cores, the graph a fresh process saw kept changing for up to 3 s after
``rclpy.init`` (gaps of up to 0.8 s between two changes, more with a dozen processes starting at once), so a fixed 0.5 s lists half a graph. Here each
verb waits for what it asks about instead: a parameter verb as soon as the node's service answers, an
echo as soon as the topic and a publisher are seen; a listing (the graph's nodes or topics, a node's or a
topic's endpoints) once nothing has changed for :data:`QUIET_S`, every participant seen is known with
both its nodes and its endpoints (:meth:`Graph.discovered_in_full`) and at least :data:`LISTEN_S` has passed
since joining: Fast DDS re-announces each participant every 3 s (``leaseDuration_announcementperiod``), so a
participant whose first announcements were lost (a dozen processes starting at once on two cores: a CI run
listed one node of five after 2 quiet seconds) is seen within one period. All give up after ``--spin-time``
(:data:`DEFAULT_SPIN_TIME`, a longest wait, not a fixed one as in ros2cli).

The node is named ``_ros2cli_<pid>`` like ros2cli's, hidden (a leading underscore), so the listings leave
it out; it offers no parameter services and no ``/rosout``. ``ROS_DOMAIN_ID`` is read by rcl as usual;
:func:`quad_common.ros_support.apply_ros_env_defaults` keeps discovery on loopback unless the user chose.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import TracebackType
from typing import Any, TypeVar

from nnmpc_controller.errors import Ros2CliError
from quad_common.ros_support import (
    apply_ros_env_defaults,
    arm_teardown_backstop,
    cancel_teardown_backstop,
    dump_tracebacks_later,
    exit_timer,
)

__all__ = [
    "DEFAULT_SPIN_TIME",
    "HIDDEN_PREFIX",
    "LISTEN_S",
    "QUIET_S",
    "Graph",
    "absolute_name",
    "is_hidden",
    "split_node_name",
]

DEFAULT_SPIN_TIME = 5.0  # s: the longest a verb waits for discovery
QUIET_S = 2.0  # s without a change after which a listing (the graph's nodes, a node's endpoints) is complete
LISTEN_S = (
    3.5  # s since joining before a listing is complete: Fast DDS's 3 s participant announcement period, and margin
)
SETTLE_S = 0.5  # s without a change in a topic's publishers before a subscription picks its QoS
POLL_S = 0.05
RESPONSE_TIMEOUT_S = 60.0  # s for a parameter service to answer once the request is sent
TEARDOWN_LIMIT_S = 10.0  # s for the node's destroy and rclpy's shutdown at the end of a command (about 10 ms)
HIDDEN_PREFIX = "_"
UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"  # rmw_dds_common's name for an endpoint whose node is not known yet

_T = TypeVar("_T")


_deferred: list[Graph] | None = None  # while a command runs under deferred_teardown: its graphs, to close after


@contextmanager
def deferred_teardown() -> Iterator[Callable[[int], None]]:
    """The graphs a command opens are closed after it, by the function yielded, given the command's exit status.

    Fast DDS's teardown of a node was seen to hang holding the GIL (in ``topic info`` and ``param get``, twice
    in three CI runs on 2026-12-25). So the command's output is flushed and its status settled first, and the
    teardown then runs under two backstops that need no GIL: every thread's traceback on stderr after
    :data:`TEARDOWN_LIMIT_S` (faulthandler), and the exit with that same status half a second later
    (:func:`quad_common.ros_support.exit_timer`). A command whose teardown hangs still ends, with its own
    status and output.
    """
    global _deferred
    _deferred = []

    def finish(status: int) -> None:
        graphs = list(_deferred or [])
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # a closed pipe: nothing more goes out anyway
                pass
        if not graphs:
            return
        dumped = dump_tracebacks_later(TEARDOWN_LIMIT_S)
        disarm = exit_timer(TEARDOWN_LIMIT_S + 0.5, status)
        try:
            for graph in graphs:
                graph.close()
        finally:
            if disarm is not None:
                disarm()
            if dumped:
                cancel_teardown_backstop()

    try:
        yield finish
    finally:
        _deferred = None


def absolute_name(name: str) -> str:
    """``name`` with a leading ``/`` (ros2cli accepts ``nnmpc_controller`` for ``/nnmpc_controller``)."""
    return name if name.startswith("/") else "/" + name


def split_node_name(full_name: str) -> tuple[str, str]:
    """``/ns/name`` -> (``name``, ``/ns``); ``/name`` -> (``name``, ``/``)."""
    namespace, _, name = absolute_name(full_name).rpartition("/")
    return name, namespace or "/"


def is_hidden(name: str) -> bool:
    """A topic, service or node name any of whose tokens starts with ``_`` (ROS 2's hidden names)."""
    return any(token.startswith(HIDDEN_PREFIX) for token in name.split("/") if token)


class Graph:
    """A context manager: rclpy initialised, a hidden node in the graph, and the waits around discovery."""

    def __init__(self, spin_time: float = DEFAULT_SPIN_TIME) -> None:
        import rclpy

        apply_ros_env_defaults()
        self.spin_time = spin_time
        rclpy.init(args=[])
        self.node: Any = rclpy.create_node(
            f"{HIDDEN_PREFIX}ros2cli_{os.getpid()}", start_parameter_services=False, enable_rosout=False
        )
        self._started = time.monotonic()

    def __enter__(self) -> Graph:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, traceback: TracebackType | None
    ) -> None:
        if _deferred is not None:  # main() tears it down once the command's output and status are settled
            _deferred.append(self)
            return
        # A teardown that hangs in Fast DDS holding the GIL (seen: ``topic info``, 10 minutes at 75 % CPU) ends
        # the process after TEARDOWN_LIMIT_S, status 1, with the tracebacks on stderr.
        arm_teardown_backstop(TEARDOWN_LIMIT_S)
        try:
            self.close()
        finally:
            cancel_teardown_backstop()

    def close(self) -> None:
        """Destroy the node and shut rclpy down."""
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown()

    def spin(self, seconds: float) -> None:
        """Process callbacks for ``seconds`` of wall time; Ctrl-C (rclpy's shutdown on SIGINT) is KeyboardInterrupt."""
        import rclpy
        from rclpy.executors import ExternalShutdownException

        end = time.monotonic() + seconds
        try:
            while (left := end - time.monotonic()) > 0:
                rclpy.spin_once(self.node, timeout_sec=min(POLL_S, left))
        except ExternalShutdownException as exc:
            raise KeyboardInterrupt from exc

    def wait_for(self, probe: Callable[[], _T | None], timeout: float | None = None) -> _T | None:
        """Spin until ``probe()`` returns something other than None (returned) or ``timeout`` (None)."""
        end = time.monotonic() + (self.spin_time if timeout is None else timeout)
        while True:
            found = probe()
            if found is not None or time.monotonic() >= end:
                return found
            self.spin(POLL_S)

    def settle(self, snapshot: Callable[[], _T], quiet_s: float = SETTLE_S) -> _T:
        """Spin until ``snapshot()`` has not changed for ``quiet_s`` (at most the spin time from the start)."""
        deadline = self._started + self.spin_time
        value = snapshot()
        changed = time.monotonic()
        while time.monotonic() - changed < quiet_s and time.monotonic() < deadline:
            self.spin(POLL_S)
            now = snapshot()
            if now != value:
                value, changed = now, time.monotonic()
        return value

    def discovered_in_full(self) -> bool:
        """Whether every participant seen so far is known with both halves of what DDS tells about it.

        A participant's nodes (``ros_discovery_info``), its publishers and its subscriptions (two streams
        of DDS endpoint discovery) arrive separately, seconds apart on a loaded machine. Every rclpy and
        rclcpp node has a ``/parameter_events`` publisher and, with its parameter services, request
        readers: an endpoint whose node is not named yet, or a (not hidden) node seen without a publisher
        or without a subscription or service, is a participant still being discovered.
        """
        if any(e.node_name == UNKNOWN_NODE_NAME for e in self.node.get_publishers_info_by_topic("/parameter_events")):
            return False
        for name, namespace in self.node.get_node_names_and_namespaces():
            if name.startswith(HIDDEN_PREFIX):
                continue  # another command line tool, like this one: nothing anyone asks about
            if not self.node.get_publisher_names_and_types_by_node(name, namespace):
                return False
            readers = self.node.get_subscriber_names_and_types_by_node(name, namespace)
            if not readers and not self.node.get_service_names_and_types_by_node(name, namespace):
                return False
        return True

    def settle_graph(self, snapshot: Callable[[], _T]) -> _T:
        """:meth:`settle` for a listing of the whole graph or of what one node or topic has: quiet for
        :data:`QUIET_S`, :meth:`discovered_in_full` and :data:`LISTEN_S` since joining (at most the spin
        time from the start)."""
        deadline = self._started + self.spin_time
        listened = self._started + min(LISTEN_S, self.spin_time)
        while True:
            value = self.settle(snapshot, QUIET_S)
            now = time.monotonic()
            if (self.discovered_in_full() and now >= listened) or now >= deadline:
                return value
            self.spin(POLL_S)

    def node_names(self, include_hidden: bool = False) -> list[str]:
        """Fully qualified names of the nodes seen now, sorted (duplicates kept, as ros2cli warns about them)."""
        names = [
            namespace + ("" if namespace.endswith("/") else "/") + name
            for name, namespace in self.node.get_node_names_and_namespaces()
        ]
        return sorted(n for n in names if include_hidden or not split_node_name(n)[0].startswith(HIDDEN_PREFIX))

    def all_node_names(self, include_hidden: bool = False) -> list[str]:
        """The whole graph's nodes, once discovery has settled (:meth:`settle_graph`)."""
        return self.settle_graph(lambda: self.node_names(include_hidden))

    def require_node(self, name: str, include_hidden: bool = False) -> str:
        """The absolute name of ``name`` once it is seen; Ros2CliError "Node not found" after the spin time."""
        full = absolute_name(name)
        if self.wait_for(lambda: full if full in self.node_names(include_hidden) else None) is None:
            raise Ros2CliError("Node not found")
        return full

    def topic_names_and_types(self, include_hidden: bool = False) -> list[tuple[str, list[str]]]:
        """(topic, types) seen now, sorted by name."""
        return sorted(
            (name, list(types))
            for name, types in self.node.get_topic_names_and_types()
            if include_hidden or not is_hidden(name)
        )

    def topic_types(self, topic: str) -> list[str] | None:
        """The types of ``topic`` once it is seen (hidden topics too), or None after the spin time."""
        return self.wait_for(lambda: dict(self.topic_names_and_types(include_hidden=True)).get(topic))

    def call(self, service_type: Any, service: str, request: Any, answer_timeout: float = RESPONSE_TIMEOUT_S) -> Any:
        """Call ``service`` once it is available (within the spin time); its response.

        Ros2CliError when the service never appears or never answers. The answer may take a while: a
        controller rebuilds itself inside its ``set_parameters`` callback.
        """
        client = self.node.create_client(service_type, service)
        try:
            if self.wait_for(lambda: True if client.service_is_ready() else None) is None:
                raise Ros2CliError(f"Wait for service timed out waiting for {service}")
            future = client.call_async(request)
            end = time.monotonic() + answer_timeout
            while not future.done() and time.monotonic() < end:
                self.spin(POLL_S)
            if not future.done():
                raise Ros2CliError(f"No answer from {service} within {answer_timeout:g} s")
            if future.result() is None:
                raise Ros2CliError(f"Exception while calling service {service}: {future.exception()}")
            return future.result()
        finally:
            self.node.destroy_client(client)
