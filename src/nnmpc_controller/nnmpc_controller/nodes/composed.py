"""A flight's nodes in one process (``nnmpc fly --compose``): a component container, in Python.

The launcher starts this module instead of one process per node. The nodes are
the same classes with the same parameters (each gets the ``--ros-args`` the
launcher would have given its own process, as its ``cli_args``), on the same
topics with the same QoS, through DDS. What changes is the plumbing under them:

- one DDS participant, so Fast DDS hands a message to a reader of the same
  process without a transport, and no process wakes another one per message;
- one executor thread (rclpy's EventsExecutor) runs every callback, the sim's tick loop spinning it.

In lockstep a flight is the same message for message: the bags' states and
commands are bit for bit those of the separate-process flight (tested). A
graph flight then takes about 1.5x less CPU and fits one core, so flights run
side by side (``nnmpc collect --workers N``) without slowing each other down.
What the separate processes give and this does not: a node that crashes here
takes the flight with it, and in realtime mode a slow controller tick delays
the sim's own loop (it runs in the same thread).

Usage (the launcher builds it)::

    python -m nnmpc_controller.nodes.composed --node recorder --ros-args -p bag_path:=b.mcap ... \\
        --node traj_gen --ros-args ... --node nnmpc_controller --ros-args ... --node quad_sim --ros-args ...

The sim's end of the flight ends the process: the publishers close first
(their last messages acknowledged), then the recorder takes what is still
queued and finishes the bag, as the launcher stops separate nodes. SIGINT or
SIGTERM does the same at the loop's next spin (never inside a callback). Exit
status: 0, 2 for a node that cannot start (its name and the problem printed,
last), 1 for an error while flying (its cause printed last), 130 for a stop
signal before the flight's end.
"""

from __future__ import annotations

import importlib
import signal
import sys
import traceback
from typing import Any

from quad_common.errors import ConfigError, StartupError
from quad_common.ros_support import close_node, exit_now, init_node_process

__all__ = ["COMPOSABLE", "main", "parse_nodes", "run"]

# The nodes that can share the process, by launcher name: module and class. The sim must be one of them
# (its tick loop spins everything) and the recorder is closed last.
COMPOSABLE = {
    "recorder": ("nnmpc_controller.nodes.recorder", "RecorderNode"),
    "traj_gen": ("traj_gen.node", "TrajGenNode"),
    "nnmpc_controller": ("nnmpc_controller.nodes.controller", "ControllerNode"),
    "quad_sim": ("quad_sim.node", "QuadSimNode"),
}


def parse_nodes(argv: list[str]) -> list[tuple[str, list[str]]]:
    """``--node NAME ARG ... --node NAME ARG ...`` as (name, that node's arguments), in the given order.

    Raises:
        ConfigError: no ``--node``, an unknown or repeated name, arguments before the first ``--node``,
            or no ``quad_sim`` (nothing would tick).
    """
    nodes: list[tuple[str, list[str]]] = []
    i = 0
    while i < len(argv):
        if argv[i] != "--node":
            raise ConfigError(f"expected --node NAME, got {argv[i]!r}")
        if i + 1 >= len(argv) or argv[i + 1] not in COMPOSABLE:
            name = argv[i + 1] if i + 1 < len(argv) else "(none)"
            raise ConfigError(f"--node {name}: unknown node; composable: {', '.join(COMPOSABLE)}")
        name, i = argv[i + 1], i + 2
        if any(name == seen for seen, _ in nodes):
            raise ConfigError(f"--node {name}: given twice")
        args = []
        while i < len(argv) and argv[i] != "--node":
            args.append(argv[i])
            i += 1
        nodes.append((name, args))
    if "quad_sim" not in (name for name, _ in nodes):
        raise ConfigError("no --node quad_sim: its tick loop is what runs the flight")
    return nodes


def main(argv: list[str] | None = None) -> None:
    try:
        nodes = parse_nodes(sys.argv[1:] if argv is None else argv)
    except ConfigError as exc:
        print(f"[ERROR] composed: {exc}", file=sys.stderr, flush=True)
        exit_now(2)
    exit_now(run(nodes))


def run(nodes: list[tuple[str, list[str]]]) -> int:
    """Build the nodes in order, fly (the sim's loop spinning all of them), close them; the exit status:
    0 flown, 1 an error, 2 a node could not start, 130 stopped by a signal before the flight's end."""
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor

    from nnmpc_controller.errors import RecorderError

    init_node_process([])  # no global ROS arguments: each node has its own
    # rclpy's EventsExecutor (C++): the Python one rebuilt the wait set of all four nodes' entities at every
    # wait, in the thread that also runs the sim's loop and every callback (README, Results, Speed).
    executor = EventsExecutor()
    stop = _StopRequest(executor)
    built: dict[str, Any] = {}
    status, error = 0, ""
    try:
        for name, args in nodes:
            try:
                built[name] = _node_class(name)(cli_args=args)
            except (StartupError, ValueError, RecorderError, ParameterException) as exc:  # as each node's main
                error, status = f"cannot start node '{name}': {exc}", 2
                break
            if stop.requested:
                break
        if not status and not stop.requested:
            for name, node in built.items():
                if name != "quad_sim":
                    executor.add_node(node)
            built["quad_sim"].run(executor, stop=lambda: stop.requested)
    except ExternalShutdownException:
        pass
    except Exception as exc:
        print(traceback.format_exc(), file=sys.stderr, flush=True)
        error, status = f"{type(exc).__name__}: {exc}", 1
    finally:
        status = max(status, _close(built, executor))
        rclpy.try_shutdown()
    if error:  # last, after the nodes' stop lines, so that the launcher's tail of the log shows it
        print(f"[ERROR] {error}", file=sys.stderr, flush=True)
    return status or (130 if stop.requested else 0)


class _StopRequest:
    """SIGINT and SIGTERM set ``requested`` (and call the executor's ``wake``), instead of raising in whatever
    callback is running (a recorder half through a write): the sim's loop ends the flight once its current
    ``spin_once`` returns (at its timeout at the latest)."""

    def __init__(self, executor: Any) -> None:
        self.requested = False
        self._executor = executor
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, signum: int, frame: object) -> None:
        self.requested = True
        self._executor.wake()


def _node_class(name: str) -> Any:
    module, cls = COMPOSABLE[name]
    return getattr(importlib.import_module(module), cls)


def _close(built: dict[str, Any], executor: Any) -> int:
    """Publishers first, the recorder last once nothing new can come (stop signals ignored meanwhile:
    finishing the bag matters more than stopping fast); 1 if a node's close failed or the bag could not
    be finished."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    status = 0
    for node in built.values():
        executor.remove_node(node)
    # Before any node is destroyed: the EventsExecutor drops its callbacks on their DDS entities here, not at
    # remove_node, which only queues that for its next spin.
    executor.shutdown(timeout_sec=0)
    for name, node in reversed(built.items()):
        if name == "recorder":
            continue
        try:
            close_node(node)
        except Exception as exc:  # the others, and the bag above all, still close
            print(f"[ERROR] closing node '{name}': {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
            status = 1
    recorder = built.get("recorder")
    if recorder is not None:
        status = max(status, _close_recorder(recorder))
    return status


def _close_recorder(recorder: Any) -> int:
    """Take what is still queued, then finish the bag whatever happened while taking it."""
    try:
        recorder.drain()
    except Exception as exc:
        print(f"[ERROR] recorder: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        status = 1
    else:
        status = 0
    finally:
        try:
            recorder.close()
        except Exception as exc:  # the launcher then recovers the file from its last complete chunk
            print(f"[ERROR] recorder: the bag could not be finished: {exc}", file=sys.stderr, flush=True)
            status = 1
    return status


if __name__ == "__main__":
    main()
