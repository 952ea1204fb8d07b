"""The pieces of ROS 2's CDR encoding that the project writes by hand (no rclpy).

A serialized ROS 2 message is a 4-byte encapsulation header (:data:`CDR_LE`:
CDR, little endian), then its fields in order, each aligned to its size
counted from the end of that header; a string is its length with the NUL, then
its bytes and the NUL. :func:`cdr_struct` turns a message's field list into one
``struct.Struct``, so a message of a fixed layout is packed or unpacked in one call
(``horizon_cdr``, the controller's predicted path); :class:`CdrReader` reads fields back in order
(``horizon_cdr``, the scene's odometry and path).
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from typing import Any

__all__ = ["CDR_LE", "TIME_END_NS", "CdrReader", "cdr_struct", "string_bytes"]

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


_U32 = struct.Struct("<I")


class CdrReader:
    """Reads CDR fields in order from a serialized message, each aligned to its size. Bytes that are not such a
    message raise ``error`` (a ValueError class of the caller's) with a message that starts with ``what``."""

    def __init__(self, data: bytes, what: str, error: type[Exception]) -> None:
        self.what, self.error = what, error
        if len(data) < 4 or data[0:2] != CDR_LE[0:2]:  # bytes 2-3 are options (XTypes: a padding count)
            raise error(f"{what}: not little-endian CDR (encapsulation header)")
        self.buf = memoryview(data)[4:]
        self.at = 0  # in the payload, after the encapsulation header

    def take(self, fmt: struct.Struct, size: int) -> tuple[Any, ...]:
        """The next ``fmt`` fields, aligned to ``size``."""
        self.at += -self.at % size
        try:
            values = fmt.unpack_from(self.buf, self.at)
        except struct.error:
            raise self.error(f"{self.what}: truncated at byte {self.at + 4} of {len(self.buf) + 4}") from None
        self.at += fmt.size
        return values

    def count(self) -> int:
        """A sequence's length; more elements than the bytes left could hold is an error."""
        n: int = self.take(_U32, 4)[0]
        if n > len(self.buf):  # a corrupt length; no sequence here can have more elements than bytes
            raise self.error(f"{self.what}: a sequence of {n} elements in {len(self.buf)} bytes")
        return n

    def string(self) -> str:
        """A string: its length with the NUL, then its bytes."""
        length = self.count()
        if length < 1 or self.at + length > len(self.buf):
            raise self.error(f"{self.what}: a string of {length} bytes at byte {self.at + 4} of {len(self.buf) + 4}")
        raw = bytes(self.buf[self.at : self.at + length])
        self.at += length
        return raw[:-1].decode(errors="replace")
