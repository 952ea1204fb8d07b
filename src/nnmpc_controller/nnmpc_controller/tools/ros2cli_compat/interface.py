"""``ros2 interface show TYPE | list`` from the installed interface files, as ros2cli prints them.

``show`` prints the type's own ``.msg`` (``.srv``, ``.action``) text line by line, comments and blank
lines kept, and after each field of a message type that type's definition, one tab deeper, without
its comments and blank lines (``--all-comments`` keeps them, ``--no-comments`` drops them at the top
too). The files are found through the ament index (``<prefix>/share/<pkg>/msg/<Type>.msg``) and the
lines parsed by rosidl_adapter, as ros2cli does. ``list`` prints every installed message, service
and action type under "Messages:", "Services:" and "Actions:".
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Iterator

from nnmpc_controller.errors import Ros2CliError

__all__ = ["add_parser", "interface_path", "interface_text", "list_interfaces"]

_SEPARATORS = ("---",)  # between request and response (services), goal, result and feedback (actions)


def interface_path(type_name: str) -> str:
    """``<prefix>/share/pkg/msg/Type.msg`` of ``pkg/msg/Type``; Ros2CliError in ros2cli's words otherwise."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    parts = type_name.split("/")
    if len(parts) != 3 or not all(parts):
        raise Ros2CliError(f"Invalid name '{type_name}'. Expected three parts separated by '/'")
    package, kind, name = parts
    try:
        share = get_package_share_directory(package)
    except PackageNotFoundError as exc:
        raise Ros2CliError(f"Unknown package '{package}'") from exc
    path = os.path.join(share, kind, f"{name}.{kind}")
    if not os.path.isfile(path):
        raise Ros2CliError(f"Could not find the interface '{path}'")
    return path


def _nested_type(package: str, name: str, line: str) -> str | None:
    """``pkg/msg/Type`` of the field on ``line`` when its type is a message, else None."""
    from rosidl_adapter.parser import parse_message_string

    if line in _SEPARATORS:
        return None
    fields = parse_message_string(package, name, line).fields
    if not fields or "/" not in str(fields[0].type):
        return None
    base = str(fields[0].type).split("[", 1)[0]
    return base.replace("/", "/msg/", 1)


def _is_comment_or_blank(package: str, name: str, line: str) -> bool:
    from rosidl_adapter.parser import parse_message_string

    return not line or (
        line not in _SEPARATORS and bool(parse_message_string(package, name, line).annotations["comment"])
    )


def _without_trailing_comment(package: str, name: str, line: str) -> str:
    from rosidl_adapter.parser import parse_message_string

    if line in _SEPARATORS:
        return line
    spec = parse_message_string(package, name, line)
    comment = spec.fields[0].annotations.get("comment") if spec.fields else None  # ros2cli: fields only
    if comment:  # from the '#' that starts it (ros2cli's cut leaves that '#' behind)
        return line[: line.rfind("#", 0, line.find(comment[0]))].strip()
    return line


def interface_text(
    type_name: str, *, comments: bool = True, nested_comments: bool = False, depth: int = 0
) -> Iterator[str]:
    """The lines ``ros2 interface show`` prints for ``type_name`` (``depth`` tabs in front of each)."""
    path = interface_path(type_name)  # first: it names a malformed type_name
    package, _, name = type_name.split("/")
    with open(path, encoding="utf-8") as handle:
        lines = [raw.rstrip() for raw in handle]
    for line in lines:
        if not comments:
            if _is_comment_or_blank(package, name, line):
                continue
            line = _without_trailing_comment(package, name, line)
        yield "\t" * depth + line if line else ""
        nested = _nested_type(package, name, line)
        if nested is not None:
            yield from interface_text(
                nested, comments=nested_comments, nested_comments=nested_comments, depth=depth + 1
            )


def list_interfaces() -> dict[str, list[str]]:
    """{"msg": [...], "srv": [...], "action": [...]}: every installed interface as ``pkg/kind/Type``, sorted."""
    from ament_index_python.resources import get_resource, get_resources

    out: dict[str, set[str]] = {"msg": set(), "srv": set(), "action": set()}
    for package in get_resources("rosidl_interfaces"):
        content, _ = get_resource("rosidl_interfaces", package)
        for entry in content.splitlines():
            kind, _, file_name = entry.partition("/")
            stem, _, ext = file_name.rpartition(".")
            if kind in out and ext in ("idl", kind):
                out[kind].add(f"{package}/{kind}/{stem}")
    return {kind: sorted(names) for kind, names in out.items()}


def _show(args: argparse.Namespace) -> int:
    top = args.all_comments or not args.no_comments
    for line in interface_text(args.type, comments=top, nested_comments=args.all_comments):
        print(line)
    return 0


def _list(args: argparse.Namespace) -> int:
    every = not (args.only_msgs or args.only_srvs or args.only_actions)
    found = list_interfaces()
    for kind, title, wanted in (
        ("msg", "Messages:", args.only_msgs),
        ("srv", "Services:", args.only_srvs),
        ("action", "Actions:", args.only_actions),
    ):
        if every or wanted:
            print(title)
            print(*[f"    {name}" for name in found[kind]], sep="\n")
    return 0


def add_parser(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``interface`` and its verbs (no graph: they read the installed files)."""
    interface = verbs.add_parser("interface", help="show information about ROS interfaces")
    sub = interface.add_subparsers(dest="interface_verb", required=True, metavar="VERB")
    p = sub.add_parser("show", help="output the interface definition")
    comments = p.add_mutually_exclusive_group()
    comments.add_argument("--all-comments", action="store_true", help="show all comments, nested ones too")
    comments.add_argument("--no-comments", action="store_true", help="show no comments or whitespace")
    p.add_argument("type", help="e.g. nav_msgs/msg/Odometry")
    p.set_defaults(func=_show)
    p = sub.add_parser("list", help="list all interface types available")
    p.add_argument("-m", "--only-msgs", action="store_true", help="print out only the messages")
    p.add_argument("-s", "--only-srvs", action="store_true", help="print out only the services")
    p.add_argument("-a", "--only-actions", action="store_true", help="print out only the actions")
    p.set_defaults(func=_list)
