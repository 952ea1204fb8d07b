"""The pieces of ROS 2's CDR encoding that the project writes by hand (no rclpy).

A serialized ROS 2 message is a 4-byte encapsulation header (:data:`CDR_LE`:
CDR, little endian), then its fields in order, each aligned to its size
counted from the end of that header; a string is its length with the NUL, then
its bytes and the NUL. :func:`cdr_struct` turns a message's field list into one
``struct.Struct``, so a message of a fixed layout is packed or unpacked in one call
(``horizon_cdr``, the controller's predicted path).
"""

from __future__ import annotations

import struct
from collections.abc import Iterable

__all__ = ["CDR_LE", "TIME_END_NS", "cdr_struct", "string_bytes"]

CDR_LE = b"\x00\x01\x00\x00"
TIME_END_NS = 2**31 * 1_000_000_000  # builtin_interfaces/Time has int32 seconds: stamps lie in [-this, this)


def string_bytes(text: str) -> bytes:
    """A CDR string's bytes after its length: the UTF-8 text and the NUL (the length counts both)."""
    return text.encode() + b"\x00"


def cdr_struct(fields: Iterable[tuple[str, int, int]]) -> struct.Struct:
    """The little-endian struct of CDR fields ``(struct code, size in bytes, count)`` in order, each field
    aligned to its size from the payload's start (padding bytes are ``x``); a ``"s"`` field of count n is n bytes."""
    fmt, offset = ["<"], 0
    for code, size, count in fields:
        pad = -offset % size
        if pad:
            fmt.append(f"{pad}x")
        fmt.append(f"{count}{code}" if count != 1 else code)
        offset += pad + size * count
    return struct.Struct("".join(fmt))
