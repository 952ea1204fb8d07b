"""Option defaults read from the dataclasses (and keyword arguments) they fill, never retyped.

A default typed twice, once in the parser and once in the spec, drifts: the
``--help`` text then promises one value while the code runs another. Every
subcommand therefore asks this module for the default of the field its option
fills, and formats the ``(default ...)`` of its help text from the same value.
``tests/nnmpc_controller/tools/test_cli_defaults.py`` checks that they agree.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
from collections.abc import Callable, Iterable
from typing import Any

__all__ = [
    "add_execution_options",
    "add_vehicle_options",
    "execution_from",
    "field_default",
    "kwarg_default",
    "number",
    "numbers",
]


def field_default(cls: type, name: str) -> Any:
    """The default of dataclass ``cls``'s field ``name`` (a ``default_factory`` is called)."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
            raise LookupError(f"{cls.__name__}.{name} has no default")
    raise LookupError(f"{cls.__name__} has no field {name!r}")


def kwarg_default(func: Callable[..., Any], name: str) -> Any:
    """The default of ``func``'s parameter ``name``."""
    default = inspect.signature(func).parameters[name].default
    if default is inspect.Parameter.empty:
        raise LookupError(f"{func.__qualname__}({name}) has no default")
    return default


def number(value: float) -> str:
    """A number as a person types it in help text: 30.0 -> ``30``, 0.15 -> ``0.15``, 2e-3 -> ``2e-3``."""
    if value != 0 and abs(value) < 1e-2:
        mantissa, exponent = f"{value:e}".split("e")
        return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"
    return f"{value:g}"


def numbers(values: Iterable[float]) -> str:
    """Numbers separated by spaces, as ``nargs`` options take them: (6.0, 10.0) -> ``6 10``."""
    return " ".join(number(v) for v in values)


def add_vehicle_options(
    parser: argparse.ArgumentParser, *, plant: str | None = None, rate_hz: float | None = None
) -> None:
    """``--vehicle NAME|PATH`` (every command that flies, trains or reads a vehicle), and, when given their
    defaults, ``--plant`` and ``--rate-hz`` (the commands that fly)."""
    from quad_common.vehicle import DEFAULT_VEHICLE, VEHICLES

    parser.add_argument(
        "--vehicle",
        default=DEFAULT_VEHICLE,
        metavar="NAME|PATH",
        help=f"vehicle: {', '.join(VEHICLES)} or a vehicle YAML file (default {DEFAULT_VEHICLE})",
    )
    if plant is not None:
        from quad_sim.simulator import PLANTS

        parser.add_argument("--plant", default=plant, help=f"plant: {', '.join(PLANTS)} (default {plant})")
    if rate_hz is not None:
        parser.add_argument(
            "--rate-hz",
            type=float,
            default=rate_hz,
            help=f"loop rate of sim, traj_gen and controller [Hz] (default {number(rate_hz)})",
        )


def add_execution_options(parser: argparse.ArgumentParser, what: str = "flights") -> None:
    """``--workers N`` and ``--ray-address ADDR``: where the command's ``what`` run (nnmpc_controller.execution)."""
    from nnmpc_controller.execution import Execution

    group = parser.add_argument_group("scale-out (Ray)")
    group.add_argument(
        "--workers",
        type=int,
        default=field_default(Execution, "workers"),
        metavar="N",
        help=f"{what} at once on a local Ray instance of N CPUs, on 127.0.0.1 only "
        f"(default {field_default(Execution, 'workers')}: one after the other, in this process)",
    )
    group.add_argument(
        "--ray-address",
        default=field_default(Execution, "address"),
        metavar="ADDR",
        help=f"run the {what} on an existing Ray cluster (`ray start --head` gives its address, e.g. HOST:6379)",
    )


def execution_from(args: argparse.Namespace) -> Any:
    """The :class:`~nnmpc_controller.execution.Execution` that ``--workers``/``--ray-address`` ask for."""
    from nnmpc_controller.execution import Execution

    return Execution(workers=args.workers, address=args.ray_address)
