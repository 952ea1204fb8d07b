"""The project's errors: one base class, so a caller can catch everything the stack raises on purpose.

Every error the packages raise for bad input (parameters, files, messages) derives
from :class:`NnmpcError` and carries a message that names the offending field.
The shared package's own errors live here; each other package keeps its own
``errors.py`` whose classes derive from the same base.
"""

from __future__ import annotations

from typing import Any

__all__ = ["ConfigError", "HorizonError", "InvalidParameterError", "NnmpcError", "StartupError", "VehicleError"]


class NnmpcError(Exception):
    """Base of every error this project raises on purpose."""


class ConfigError(NnmpcError, ValueError):
    """A setting, option or input that cannot be used (a spec's field, a model's shape, a message's content).

    The message names it; ``field`` carries the name where the raiser knows one (None otherwise).
    """

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


class InvalidParameterError(NnmpcError, ValueError):
    """A parameter value is out of range or inconsistent; the message names it."""

    def __init__(self, name: str, value: Any, reason: str) -> None:
        super().__init__(f"parameter '{name}' = {value!r} is invalid: {reason}")
        self.name = name
        self.value = value
        self.reason = reason


class HorizonError(NnmpcError, ValueError):
    """A reference message that cannot be used; the message says why."""


class StartupError(NnmpcError, RuntimeError):
    """A node cannot start (bad parameter, missing file): reported without a traceback, exit status 2."""


class VehicleError(NnmpcError, ValueError):
    """A vehicle description that cannot be used: ``.path`` names the file, ``.field`` the offending field.

    Callers branch on ``.field`` (a dotted path such as ``rotors[2].spin``), never on the message text.
    """

    def __init__(self, path: str, field: str, reason: str) -> None:
        super().__init__(f"vehicle file {path}: field '{field}': {reason}")
        self.path = path
        self.field = field
        self.reason = reason
