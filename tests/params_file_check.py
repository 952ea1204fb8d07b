"""Shared checks of a shipped parameter file against the node that declares the parameters.

The file must name exactly the node's declared parameters (commented-out lines for those without a default
count as named), carry each declared default, and be loadable by rcl: a node started with ``--ros-args
--params-file`` on a copy with one value changed gets that value.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from nnmpc_controller.tools.params_files import (
    ROS_BUILTIN,  # declared by rclpy on every node
    shipped_file,
    shipped_names,
)

__all__ = ["assert_file_is_the_declarations", "value_from_a_params_file"]


def _declared(node: Any) -> dict[str, Any]:
    return {name: p.value for name, p in node._parameters.items() if name not in ROS_BUILTIN}


def assert_file_is_the_declarations(name: str, make_node: Callable[..., Any], overridden: tuple[str, ...] = ()) -> None:
    """Same names, same default values and types (but for ``overridden``, which ``make_node`` sets)."""
    node = make_node()
    try:
        declared = _declared(node)
    finally:
        node.destroy_node()
    assert shipped_names(name) == set(declared)
    shipped = yaml.safe_load(shipped_file(name).read_text())[name]["ros__parameters"]
    for key, value in shipped.items():
        if key in overridden:
            continue
        got = declared[key]
        if isinstance(value, list):
            assert list(got) == value, key
        else:
            assert got == value and type(got) is type(value), key
    for key in set(declared) - set(shipped):  # commented out: no default value
        assert declared[key] is None, key


def value_from_a_params_file(
    name: str, make_node: Callable[..., Any], tmp: Path, changed: dict[str, Any], read: str
) -> Any:
    """Start ``make_node(context=...)`` with ``--params-file`` on the shipped file with ``changed``; ``read``'s value."""
    import rclpy

    data = yaml.safe_load(shipped_file(name).read_text())
    data[name]["ros__parameters"].update(changed)
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    context = rclpy.Context()
    rclpy.init(args=["--ros-args", "--params-file", str(path)], context=context)
    try:
        node = make_node(context=context)
        try:
            return node.get_parameter(read).value
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
