"""A ROS message as the YAML ``ros2 topic echo`` prints, without rosidl_runtime_py (not on PyPI).

The output is the one rosidl_runtime_py's ``message_to_yaml`` gives: fields in .msg order (from the
generated class's ``get_fields_and_field_types()``, with ``SLOT_TYPES`` for the array kinds), nested
messages as nested mappings, numeric arrays as block lists, ``bytes`` as text, sequences, strings and
bytes longer than ``truncate_length`` cut with a ``'...'`` element, block style, no line wrapping.
Floats are written by PyYAML's ``repr``-based representer, so the text parses back to the same values.
"""

from __future__ import annotations

import array
import sys
from collections.abc import Mapping
from typing import Any

import numpy as np
import yaml

__all__ = ["message_to_plain", "message_to_yaml"]


class _OrderedDumper(yaml.SafeDumper):
    """A SafeDumper that keeps each mapping in field order instead of sorting its keys."""


def _represent_in_order(dumper: yaml.SafeDumper, data: dict[str, Any]) -> yaml.MappingNode:
    return dumper.represent_mapping("tag:yaml.org,2002:map", list(data.items()))


_OrderedDumper.add_representer(dict, _represent_in_order)


def _type_name(value_type: Any) -> str:
    from rosidl_parser import definition as d

    if isinstance(value_type, d.BasicType):
        return str(value_type.typename)
    if isinstance(value_type, d.AbstractString):
        return "string"
    if isinstance(value_type, d.AbstractWString):
        return "wstring"
    if isinstance(value_type, d.NamespacedType):
        return "/".join(value_type.namespaced_name())
    return "unknown"


def _array_summary(value: Any, field_type: Any) -> str | None:
    """``<array type: double[36]>`` and the like for ``--no-arr``; None when the field is not an array."""
    from rosidl_parser import definition as d

    if isinstance(field_type, d.Array):
        return f"<array type: {_type_name(field_type.value_type)}[{field_type.size}]>"
    if isinstance(field_type, d.BoundedSequence):
        return f"<sequence type: {_type_name(field_type.value_type)}[{field_type.maximum_size}], length: {len(value)}>"
    if isinstance(field_type, d.UnboundedSequence):
        return f"<sequence type: {_type_name(field_type.value_type)}, length: {len(value)}>"
    return None


def _plain(value: Any, field_type: Any, limit: int | None, no_arr: bool, no_str: bool) -> Any:
    """One field's value as plain YAML-able data (see the module docstring for the rules)."""
    if isinstance(value, bytes):
        text = "".join(chr(c) for c in value[:limit])
        return text + "..." if limit is not None and len(value) > limit else text
    if isinstance(value, str):
        if no_str:
            return f"<string length: <{len(value)}>>"
        return value[:limit] + "..." if limit is not None and len(value) > limit else value
    if isinstance(value, (list, tuple, array.array, np.ndarray)):
        summary = _array_summary(value, field_type) if no_arr and field_type is not None else None
        if summary is not None:
            return summary
        items = [_plain(v, None, limit, no_arr, no_str) for v in list(value)[:limit]]
        return [*items, "..."] if limit is not None and len(value) > limit else items
    if isinstance(value, Mapping):
        return {str(k): _plain(v, None, limit, no_arr, no_str) for k, v in value.items()}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (bool, int, float)):
        return value
    return message_to_plain(value, truncate_length=limit, no_arr=no_arr, no_str=no_str)


def message_to_plain(
    msg: Any, *, truncate_length: int | None = None, no_arr: bool = False, no_str: bool = False
) -> dict[str, Any]:
    """The message as nested dicts and lists in field order (what :func:`message_to_yaml` dumps)."""
    names = list(msg.get_fields_and_field_types())
    return {
        name: _plain(getattr(msg, name), slot, truncate_length, no_arr, no_str)
        for name, slot in zip(names, msg.SLOT_TYPES)
    }


def message_to_yaml(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False, no_str: bool = False) -> str:
    """The message as block-style YAML text, ending with a newline (``ros2 topic echo`` adds ``---``)."""
    plain = message_to_plain(msg, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)
    return yaml.dump(plain, Dumper=_OrderedDumper, allow_unicode=True, width=sys.maxsize, default_flow_style=False)
