"""Errors of the nnmpc_controller package, all under the project's one base class.

Every class here derives from :class:`quad_common.errors.NnmpcError` (so ``except NnmpcError`` catches
anything the stack raises on purpose) and from the built-in its callers have always caught
(``ValueError`` for bad input, ``RuntimeError`` for a run that could not go on). Each message names the
field, file or node at fault; where a caller needs that name it is an attribute, never parsed from the text.
The modules that raise them import them from here.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from quad_common.errors import ConfigError, HorizonError, InvalidParameterError, NnmpcError, StartupError

__all__ = [
    "BagReadError",
    "ConfigError",
    "DatasetError",
    "FlightError",
    "FlightSpecError",
    "GraphConflictError",
    "HorizonError",
    "InvalidParameterError",
    "LookupFailure",
    "MPCConfigError",
    "ModelArtifactError",
    "NnmpcError",
    "RecorderError",
    "Ros2CliError",
    "StartupError",
    "UnknownControllerError",
]


class BagReadError(NnmpcError, RuntimeError):
    """A bag that cannot be read; the message names the file and the problem."""


class DatasetError(NnmpcError, ValueError):
    """Training data that cannot be used; the message names the file or flight and why."""


class UnknownControllerError(NnmpcError, ValueError):
    """No controller of that name."""


class ModelArtifactError(NnmpcError, ValueError):
    """A model folder that cannot be used; the message names the folder and the problem."""

    def __init__(self, path: Path | str, reason: str) -> None:
        super().__init__(f"model artifact {path}: {reason}")
        self.path = Path(path)
        self.reason = reason


class RecorderError(NnmpcError, RuntimeError):
    """A recording could not be started, written or finished."""


class FlightError(NnmpcError, RuntimeError):
    """A flight that could not start or did not finish; the message names the node or option."""


class GraphConflictError(FlightError):
    """Another graph publishes on a flight's topics, on its DDS domain: the flight is stopped."""


class FlightSpecError(FlightError, ValueError):
    """A flight asked for something that cannot be (an unknown vehicle, plant or controller, a bad rate): nothing
    is started, and the command exits with status 2. ``option`` names the command-line option."""

    def __init__(self, option: str, message: str) -> None:
        super().__init__(message if message.startswith(option) else f"{option}: {message}")
        self.option = option


class LookupFailure(NnmpcError, RuntimeError):
    """Package or executable not found (``ros2 run``); the message says which."""


class Ros2CliError(NnmpcError, RuntimeError):
    """A ``ros2`` verb that cannot answer: an unknown node, topic or type, a refused value, an unreadable bag.

    The message is what ros2cli prints in that case ("Node not found", "Unknown topic '/x'"); the command
    prints it on stderr and exits 1.
    """


class MPCConfigError(NnmpcError, ValueError):
    """An MPC setting out of range, or inconsistent with others.

    ``name`` is the field at fault and ``value`` its value; ``fields`` is
    ``name`` first, then every other field the rule involves (a caller that
    changed only ``horizon`` can say so when ``attitude_horizon`` no longer fits).
    """

    def __init__(self, name: str, value: Any, reason: str, *, involves: tuple[str, ...] = (), sep: str = " ") -> None:
        super().__init__(f"MPC parameter '{name}' = {value!r}{sep}{reason}")
        self.name = name
        self.value = value
        self.reason = reason
        self.fields = (name, *involves)
