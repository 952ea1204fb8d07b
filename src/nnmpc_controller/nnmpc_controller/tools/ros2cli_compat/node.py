"""``ros2 node list | info`` on rclpy, printing what ros2cli prints.

``list`` prints the fully qualified names, sorted (``-a`` with the hidden ones, ``-c`` only their count);
``info NODE`` prints the node's name, then its Subscribers, Publishers, Service Servers, Service Clients,
Action Servers and Action Clients, each entry as ``    name: type`` (hidden names only with
``--include-hidden``). An unknown node is ros2cli's "Unable to find node '/x'".
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from nnmpc_controller.errors import Ros2CliError
from nnmpc_controller.tools.ros2cli_compat.graph import Graph, absolute_name, is_hidden, split_node_name

__all__ = ["add_parser", "node_interfaces"]

_DUPLICATES = (
    "WARNING: Be aware that there are nodes in the graph that share an exact name, which can have unintended "
    "side effects."
)


def node_interfaces(graph: Graph, full_name: str, include_hidden: bool = False) -> list[tuple[str, list[Any]]]:
    """The sections of ``ros2 node info``: (title, [(name, types), ...]) in ros2cli's order."""
    from rclpy.action.graph import get_action_client_names_and_types_by_node, get_action_server_names_and_types_by_node

    name, namespace = split_node_name(full_name)
    node = graph.node
    sections = (
        ("Subscribers", node.get_subscriber_names_and_types_by_node(name, namespace)),
        ("Publishers", node.get_publisher_names_and_types_by_node(name, namespace)),
        ("Service Servers", node.get_service_names_and_types_by_node(name, namespace)),
        ("Service Clients", node.get_client_names_and_types_by_node(name, namespace)),
        ("Action Servers", get_action_server_names_and_types_by_node(node, name, namespace)),
        ("Action Clients", get_action_client_names_and_types_by_node(node, name, namespace)),
    )
    return [
        (title, sorted((n, list(t)) for n, t in entries if include_hidden or not is_hidden(n)))
        for title, entries in sections
    ]


def _list(args: argparse.Namespace) -> int:
    with Graph(args.spin_time) as graph:
        names = graph.all_node_names(include_hidden=args.all)
    if args.count_nodes:
        print(len(names))
    elif names:
        if len(set(names)) < len(names):
            print(_DUPLICATES, file=sys.stderr)
        print(*names, sep="\n")
    return 0


def _info(args: argparse.Namespace) -> int:
    full = absolute_name(args.node_name)
    with Graph(args.spin_time) as graph:
        seen = graph.wait_for(lambda: graph.node_names(True).count(full) or None)
        if seen is None:
            raise Ros2CliError(f"Unable to find node '{args.node_name}'")
        if seen > 1:
            print(
                f'There are {seen} nodes in the graph with the exact name "{full}". You are seeing information '
                "about only one of them.",
                file=sys.stderr,
            )
        sections = graph.settle_graph(lambda: node_interfaces(graph, full, args.include_hidden))
    print(full)
    for title, entries in sections:
        print(f"  {title}:")
        print(*[f"    {name}: {', '.join(types)}" for name, types in entries], sep="\n")
    return 0


def add_parser(verbs: argparse._SubParsersAction[argparse.ArgumentParser], spin: argparse.ArgumentParser) -> None:
    """Add ``node`` and its verbs; ``spin`` is the parent parser holding ``--spin-time``."""
    node = verbs.add_parser("node", help="various node related sub-commands")
    sub = node.add_subparsers(dest="node_verb", required=True, metavar="VERB")
    p = sub.add_parser("list", parents=[spin], help="output a list of available nodes")
    p.add_argument("-a", "--all", action="store_true", help="display all nodes even hidden ones")
    p.add_argument("-c", "--count-nodes", action="store_true", help="only display the number of nodes discovered")
    p.set_defaults(func=_list)
    p = sub.add_parser("info", parents=[spin], help="output information about a node")
    p.add_argument("node_name", help="fully qualified node name, e.g. /nnmpc_controller")
    p.add_argument("--include-hidden", action="store_true", help="display hidden topics, services and actions too")
    p.set_defaults(func=_info)
