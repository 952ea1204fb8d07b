"""FlightSpec.validate: bad options are refused before any process starts, as the project's error type."""

from __future__ import annotations

import pytest

from nnmpc_controller.tools.launcher import FlightError, FlightSpec
from quad_common.errors import NnmpcError


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"mode": "fast"}, "--mode 'fast': must be lockstep or realtime"),
        ({"duration": 0.0}, "--duration 0.0: must be > 0 s"),
        ({"controller": "nope"}, "--controller 'nope': unknown"),
        ({"params": {"nobody": {"a": "1"}}}, "--param for unknown node(s) ['nobody']"),
    ],
)
def test_bad_spec_is_refused_naming_the_option(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(FlightError) as info:
        FlightSpec(**kwargs).validate()  # type: ignore[arg-type]
    assert str(info.value).startswith(message)
    assert isinstance(info.value, NnmpcError) and isinstance(info.value, RuntimeError)


def test_default_spec_is_valid() -> None:
    FlightSpec().validate()
