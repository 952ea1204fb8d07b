"""``ros2 bag info BAG`` in rosbag2's (Jazzy) layout, from :func:`nnmpc_controller.bags.info.read_bag_info`.

The lines are rosbag2_py's ``format_bag_meta_data``: Files, Bag size (B, KiB, MiB with one decimal),
Storage id, ROS Distro, Duration (seconds with nine decimals), Start and End (local time, then seconds
since the epoch), Messages, then one "Topic information" line per topic sorted by name (Topic, Type,
Count, Serialization Format), then the services (recorded service events: none in this project's bags).
BAG is the ``.mcap`` file itself (rosbag2 also takes the folder around it; so does this, when the
folder holds exactly one ``.mcap``). A missing path is argparse's error, as ``ros2 bag info`` reports it.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING

from nnmpc_controller.errors import BagReadError, Ros2CliError

if TYPE_CHECKING:  # the reading (mcap and the bag modules) is imported by the verb, not by every ``ros2`` command
    from nnmpc_controller.bags.info import BagInfo

__all__ = ["add_parser", "format_bag_info", "format_size", "format_time_point"]

_INDENT = 19  # rosbag2's: under the first topic, after "Topic information: "


def format_size(size_bytes: int) -> str:
    """rosbag2's file size: ``512 B``, ``12.3 KiB``, ``1.2 MiB`` (binary units, one decimal above bytes)."""
    size, index = float(size_bytes), 0
    units = ("B", "KiB", "MiB", "GiB", "TiB")
    while size >= 1024 and index < len(units) - 1:
        size /= 1024
        index += 1
    return f"{size:.0f} {units[0]}" if index == 0 else f"{size:.1f} {units[index]}"


def _seconds(t_ns: int) -> str:
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return f"{sec}.{nsec:09d}"


def format_time_point(t_ns: int) -> str:
    """``Jan  1 1970 00:00:00.100000000 (0.100000000)``: local date and time, then seconds since the epoch."""
    sec, nsec = divmod(t_ns, 1_000_000_000)
    local = time.localtime(sec)
    return f"{time.strftime('%b %e %Y', local)} {time.strftime('%H:%M:%S', local)}.{nsec:09d} ({_seconds(t_ns)})"


def format_bag_info(info: BagInfo) -> str:
    """The text ``ros2 bag info`` prints for ``info`` (it starts with an empty line, as rosbag2's does)."""
    start = info.start_ns or 0
    pad = " " * _INDENT
    lines = [
        "",
        f"Files:             {info.path.name}",
        f"Bag size:          {format_size(info.size_bytes)}",
        f"Storage id:        {info.storage_id}",
        f"ROS Distro:        {info.ros_distro}",
        f"Duration:          {_seconds(info.duration_ns)}s",
        f"Start:             {format_time_point(start)}",
        f"End:               {format_time_point(start + info.duration_ns)}",
        f"Messages:          {info.message_count}",
    ]
    topics = [
        f"Topic: {t.name} | Type: {t.type} | Count: {t.count} | Serialization Format: {t.serialization_format}"
        for t in info.topics
    ]
    lines.append("Topic information: " + (topics[0] if topics else ""))
    lines += [pad + line for line in topics[1:]]
    lines += ["Service:           0", "Service information: "]
    return "\n".join(lines) + "\n"


def _bag_file(path: str) -> Path:
    """The .mcap file of BAG: the file itself, or the one .mcap in the folder BAG."""
    bag = Path(path)
    if bag.is_dir():
        files = sorted(bag.glob("*.mcap"))
        if len(files) != 1:
            raise Ros2CliError(f"'{path}' holds {len(files)} .mcap files; name the file")
        return files[0]
    return bag


def _existing_path(value: str) -> str:
    if not os.path.exists(value):
        raise argparse.ArgumentTypeError(f"Bag path '{value}' does not exist!")
    return value


def _info(args: argparse.Namespace) -> int:
    from nnmpc_controller.bags.info import read_bag_info

    try:
        info = read_bag_info(_bag_file(args.bag_path))
    except BagReadError as exc:
        raise Ros2CliError(str(exc)) from exc
    print(format_bag_info(info))  # rosbag2 ends its text with a newline and prints one more
    return 0


def add_parser(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``bag`` with its one verb here, ``info`` (no graph: it reads the file)."""
    bag = verbs.add_parser("bag", help="various rosbag related sub-commands (here: info)")
    sub = bag.add_subparsers(dest="bag_verb", required=True, metavar="VERB")
    p = sub.add_parser("info", help="print information about a bag to the screen")
    p.add_argument("bag_path", type=_existing_path, help="the .mcap file (or the folder holding it)")
    p.set_defaults(func=_info)
