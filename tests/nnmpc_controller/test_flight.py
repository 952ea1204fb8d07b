"""The one flight record: shapes checked by field name, NaN defaults, a frozen copy, the tick period; and that
the harness and the bag reader both make it (with the fields each source has)."""

from __future__ import annotations

import numpy as np
import pytest

from nnmpc_controller.analysis.harness import fly_closed_loop
from nnmpc_controller.controllers import make_controller
from nnmpc_controller.flight import Flight, FlightRecordError
from quad_common import QuadParams
from quad_common.errors import NnmpcError
from traj_gen import make_trajectory


def arrays(k: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.arange(k) * 0.1, np.zeros((k, 12)), np.ones((k, 4))


def test_missing_reference_is_nan_and_optional_arrays_are_none() -> None:
    fl = Flight(*arrays(5), name="a")
    assert fl.reference.shape == (5, 3) and np.all(np.isnan(fl.reference))
    assert fl.reference_yaw.shape == (5,) and np.all(np.isnan(fl.reference_yaw))
    assert fl.tick_seconds is None and fl.fallback_levels is None
    assert dict(fl.diagnostics) == {} and dict(fl.counts) == {} and fl.unusable == 0 and fl.name == "a"


def test_tick_period_is_the_median_step() -> None:
    t = np.array([0.0, 0.1, 0.2, 0.5, 0.6])
    assert Flight(t, np.zeros((5, 12)), np.zeros((5, 4))).dt == pytest.approx(0.1, abs=1e-15)
    assert np.isnan(Flight(np.zeros(1), np.zeros((1, 12)), np.zeros((1, 4))).dt)


@pytest.mark.parametrize(
    "field, value",
    [
        ("states", np.zeros((5, 11))),
        ("commands", np.zeros((4, 4))),
        ("reference", np.zeros((5, 2))),
        ("reference_yaw", np.zeros(6)),
        ("tick_seconds", np.zeros(4)),
        ("fallback_levels", np.zeros((5, 1))),
    ],
)
def test_a_wrong_shape_is_refused_by_field_name(field: str, value: np.ndarray) -> None:
    t, states, commands = arrays(5)
    kwargs = {"t": t, "states": states, "commands": commands, field: value}
    with pytest.raises(FlightRecordError) as info:
        Flight(**kwargs)
    assert info.value.field == field
    assert isinstance(info.value, NnmpcError) and isinstance(info.value, ValueError)


def test_a_wrong_diagnostics_length_is_refused_by_name() -> None:
    with pytest.raises(FlightRecordError) as info:
        Flight(*arrays(5), diagnostics={"compute_ms": np.zeros(3)})
    assert info.value.field == "diagnostics['compute_ms']"


def test_the_record_holds_a_read_only_copy() -> None:
    t, states, commands = arrays(5)
    fl = Flight(t, states, commands)
    states[0, 0] = 7.0  # the caller's array changes; the flight does not
    assert fl.states[0, 0] == 0.0
    with pytest.raises(ValueError):
        fl.states[0, 0] = 1.0
    with pytest.raises(AttributeError):
        fl.name = "b"  # type: ignore[misc]


def test_the_harness_flight_carries_its_reference_yaw_compute_times_and_levels() -> None:
    params = QuadParams()
    traj = make_trajectory("rd3")
    fl = fly_closed_loop(make_controller("geometric", params), traj, 2.0, params)
    assert len(fl.t) == 20 and np.array_equal(fl.t, np.arange(20) * 0.1)
    assert np.array_equal(fl.reference, np.array([traj(k * 0.1).position for k in range(20)]))
    assert np.array_equal(fl.reference_yaw, np.unwrap([traj(k * 0.1).yaw for k in range(20)]))
    assert fl.tick_seconds is not None and fl.tick_seconds.shape == (20,) and np.all(fl.tick_seconds > 0)
    assert fl.fallback_levels is not None and np.array_equal(fl.fallback_levels, np.zeros(20))
    assert dict(fl.counts) == {} and dict(fl.diagnostics) == {}


def test_a_flight_s_vehicle_comes_from_its_metadata_with_the_hash_checked() -> None:
    from nnmpc_controller.flight import flight_params
    from quad_common import QuadParams, load_vehicle

    t = np.arange(3) * 0.01
    base = {"t": t, "states": np.zeros((3, 12)), "commands": np.zeros((3, 4))}
    assert flight_params(Flight(**base)) == QuadParams()  # no record: the paper's (bags from before vehicles)
    hb = load_vehicle("hummingbird")
    meta = {"vehicle": "hummingbird", "vehicle_name": "hummingbird", "vehicle_hash": hb.content_hash()}
    assert flight_params(Flight(**base, meta=meta)) == hb.to_quad_params()
    with pytest.raises(FlightRecordError) as info:
        flight_params(Flight(**base, meta={**meta, "vehicle_hash": "0" * 64}))
    assert info.value.field == "vehicle"
