"""``ros2 param list | get | set | dump | describe`` through a node's parameter services, as ros2cli does.

- ``set NODE NAME VALUE``: VALUE is read as YAML (``1.0`` a double, ``5`` an integer, ``[1.0, 2.0]`` a
  double array, ``true`` a boolean, anything else a string), exactly rclpy's ``get_parameter_value``, and
  sent to the node's ``set_parameters`` service, so the node's own validation decides. "Set parameter
  successful", or "Setting parameter failed: <reason>" on stderr and exit status 1 (ros2cli prints the
  same line but exits 0; a script needs to know).
- ``get NODE NAME``: ros2cli's "Double value is: 1.0" (``--hide-type``: the value only).
- ``dump NODE``: ``{/node: {ros__parameters: {...}}}`` as YAML on stdout, dotted names nested
  (``mpc.horizon`` -> ``mpc: {horizon: ...}``), which ``--ros-args --params-file`` loads back.
- An unknown node is ros2cli's "Node not found" (exit 1).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import yaml

from nnmpc_controller.errors import Ros2CliError
from nnmpc_controller.tools.ros2cli_compat.graph import Graph

__all__ = ["add_parser", "get_label", "nest_parameters"]

_TYPE_NAMES = {
    1: "boolean",
    2: "integer",
    3: "double",
    4: "string",
    5: "byte array",
    6: "boolean array",
    7: "integer array",
    8: "double array",
    9: "string array",
    0: "not set",
}
# ParameterType -> (ros2cli's label in ``param get``, the ParameterValue field holding the value)
_GET_LABELS = {
    1: ("Boolean value is:", "bool_value"),
    2: ("Integer value is:", "integer_value"),
    3: ("Double value is:", "double_value"),
    4: ("String value is:", "string_value"),
    5: ("Byte values are:", "byte_array_value"),
    6: ("Boolean values are:", "bool_array_value"),
    7: ("Integer values are:", "integer_array_value"),
    8: ("Double values are:", "double_array_value"),
    9: ("String values are:", "string_array_value"),
}


def get_label(value: Any) -> tuple[str, Any]:
    """(ros2cli's label, the value) of a ``rcl_interfaces/ParameterValue`` as ``ros2 param get`` prints them."""
    if value.type == 0:
        return "Parameter not set.", None
    if value.type not in _GET_LABELS:
        raise Ros2CliError(f"Unknown parameter type '{value.type}'")
    label, attribute = _GET_LABELS[value.type]
    return label, getattr(value, attribute)


def nest_parameters(values: dict[str, Any]) -> dict[str, Any]:
    """Dotted names as nested mappings, as ``ros2 param dump`` writes them (``a.b: 1`` -> ``a: {b: 1}``)."""
    out: dict[str, Any] = {}
    for name, value in values.items():
        *parents, leaf = name.split(".")
        level = out
        for part in parents:
            level = level.setdefault(part, {})
        level[leaf] = value
    return out


def _list_names(graph: Graph, node: str) -> list[str]:
    from rcl_interfaces.srv import ListParameters

    return sorted(graph.call(ListParameters, f"{node}/list_parameters", ListParameters.Request()).result.names)


def _get_values(graph: Graph, node: str, names: list[str]) -> list[Any]:
    from rcl_interfaces.srv import GetParameters

    return list(graph.call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=names)).values)


def _describe(graph: Graph, node: str, names: list[str]) -> list[Any]:
    from rcl_interfaces.srv import DescribeParameters

    request = DescribeParameters.Request(names=names)
    return list(graph.call(DescribeParameters, f"{node}/describe_parameters", request).descriptors)


def _list(args: argparse.Namespace) -> int:
    with Graph(args.spin_time) as graph:
        if args.node_name:
            nodes = [graph.require_node(args.node_name)]
        else:
            services = {name for name, _ in graph.node.get_service_names_and_types()}
            nodes = [n for n in graph.all_node_names() if f"{n}/list_parameters" in services]
        for node in nodes:
            if not args.node_name:
                print(f"{node}:")
            names = _list_names(graph, node)
            types = (
                {d.name: _TYPE_NAMES.get(d.type, "unknown") for d in _describe(graph, node, names)}
                if args.param_type
                else {}
            )
            for name in names:
                print(f"  {name} (type: {types[name]})" if args.param_type else f"  {name}")
    return 0


def _get(args: argparse.Namespace) -> int:
    with Graph(args.spin_time) as graph:
        node = graph.require_node(args.node_name)
        values = _get_values(graph, node, [args.parameter_name])
    if not values:
        raise Ros2CliError("Parameter not set")
    label, value = get_label(values[0])
    if args.hide_type:
        print(value)
    else:
        print(label, value) if value is not None else print(label)
    return 0


def _set(args: argparse.Namespace) -> int:
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import get_parameter_value

    with Graph(args.spin_time) as graph:
        node = graph.require_node(args.node_name)
        parameter = Parameter(name=args.parameter_name, value=get_parameter_value(args.value))
        response = graph.call(SetParameters, f"{node}/set_parameters", SetParameters.Request(parameters=[parameter]))
    result = response.results[0]
    if not result.successful:
        print("Setting parameter failed" + (f": {result.reason}" if result.reason else ""), file=sys.stderr)
        return 1
    print("Set parameter successful" + (f": {result.reason}" if result.reason else ""))
    return 0


def _dump(args: argparse.Namespace) -> int:
    from rclpy.parameter import parameter_value_to_python

    with Graph(args.spin_time) as graph:
        node = graph.require_node(args.node_name)
        names = _list_names(graph, node)
        values = _get_values(graph, node, names)
    plain = {name: parameter_value_to_python(value) for name, value in zip(names, values)}
    print(yaml.dump({node: {"ros__parameters": nest_parameters(plain)}}, default_flow_style=False))
    return 0


def _print_descriptor(descriptor: Any) -> None:
    print("Parameter name:", descriptor.name)
    print("  Type:", _TYPE_NAMES.get(descriptor.type, "unknown"))
    if descriptor.description:
        print("  Description:", descriptor.description)
    ranges = list(descriptor.floating_point_range) + list(descriptor.integer_range)
    if descriptor.read_only or ranges or descriptor.additional_constraints or descriptor.dynamic_typing:
        print("  Constraints:")
        if descriptor.read_only:
            print("    Read only: true")
        if descriptor.dynamic_typing:
            print("    Dynamic typing: true")
        if ranges:
            print("    Min value:", ranges[0].from_value)
            print("    Max value:", ranges[0].to_value)
            if ranges[0].step:
                print("    Step:", ranges[0].step)
        if descriptor.additional_constraints:
            print("    Additional constraints:", descriptor.additional_constraints)


def _describe_verb(args: argparse.Namespace) -> int:
    with Graph(args.spin_time) as graph:
        node = graph.require_node(args.node_name)
        descriptors = _describe(graph, node, args.parameter_names)
    for descriptor in descriptors:
        _print_descriptor(descriptor)
    return 0


def add_parser(verbs: argparse._SubParsersAction[argparse.ArgumentParser], spin: argparse.ArgumentParser) -> None:
    """Add ``param`` and its verbs; ``spin`` is the parent parser holding ``--spin-time``."""
    param = verbs.add_parser("param", help="various param related sub-commands")
    sub = param.add_subparsers(dest="param_verb", required=True, metavar="VERB")
    p = sub.add_parser("list", parents=[spin], help="output a list of available parameters")
    p.add_argument("node_name", nargs="?", help="name of the ROS node (default: every node)")
    p.add_argument("--param-type", action="store_true", help="print parameter types with parameter names")
    p.set_defaults(func=_list)
    p = sub.add_parser("get", parents=[spin], help="get parameter")
    p.add_argument("node_name")
    p.add_argument("parameter_name")
    p.add_argument("--hide-type", action="store_true", help="hide the type information")
    p.set_defaults(func=_get)
    p = sub.add_parser("set", parents=[spin], help="set parameter (VALUE read as YAML), validated by the node")
    p.add_argument("node_name")
    p.add_argument("parameter_name")
    p.add_argument("value")
    p.set_defaults(func=_set)
    p = sub.add_parser("dump", parents=[spin], help="print a node's parameters as a --params-file YAML")
    p.add_argument("node_name")
    p.set_defaults(func=_dump)
    p = sub.add_parser("describe", parents=[spin], help="show descriptive information about declared parameters")
    p.add_argument("node_name")
    p.add_argument("parameter_names", nargs="+")
    p.set_defaults(func=_describe_verb)
