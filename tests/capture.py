"""Stands in for a publisher's ``publish`` in the node-callback tests and keeps what was published."""

from __future__ import annotations


class Capture:
    def __init__(self) -> None:
        self.messages: list[object] = []

    def __call__(self, msg: object) -> None:
        self.messages.append(msg)
