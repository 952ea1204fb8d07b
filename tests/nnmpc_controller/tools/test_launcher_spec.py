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
        ({"controller": "geometric", "model": "models/mine"}, "--model models/mine: controller 'geometric' flies no"),
    ],
)
def test_bad_spec_is_refused_naming_the_option(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(FlightError) as info:
        FlightSpec(**kwargs).validate()  # type: ignore[arg-type]
    assert str(info.value).startswith(message)
    assert isinstance(info.value, NnmpcError) and isinstance(info.value, RuntimeError)


def test_default_spec_is_valid() -> None:
    FlightSpec().validate()


def test_the_start_state_follows_the_shape_options_given_to_traj_gen() -> None:
    from nnmpc_controller.tools.launcher import _node_params
    from traj_gen import TrajectoryError, make_trajectory

    spec = FlightSpec(trajectory="circle", params={"traj_gen": {"radius": "8.0", "height": "6", "speed": "0.0"}})
    start = _node_params(spec)["quad_sim"]["initial_state"]
    want = make_trajectory("circle", radius=8.0, height=6.0).start_state()  # speed 0: the default, as traj_gen reads it
    assert start == [float(v) for v in want]
    assert start[:3] == [0.0, 8.0, 5.0]  # 1 m below the circle's first point (0, r, h)
    offset = FlightSpec(params={"traj_gen": {"offset": "[1.0, 2.0, 7.0]"}})
    assert _node_params(offset)["quad_sim"]["initial_state"][:3] == [
        1.0,
        5.0,
        9.0,
    ]  # rd1 at t = 0 is (0, 3, 3), + offset, 1 m down
    with pytest.raises(TrajectoryError, match="speed"):
        FlightSpec(trajectory="rd1", params={"traj_gen": {"speed": "3.0"}}).validate()


def test_shape_options_may_be_given_as_values_as_well_as_text() -> None:
    """nnmpc collect passes numbers, nnmpc fly --param passes text: both give the same start."""
    from nnmpc_controller.tools.launcher import _node_params

    as_text = FlightSpec(trajectory="random", params={"traj_gen": {"seed": "3", "z_center": "8.0"}})
    as_values = FlightSpec(trajectory="random", params={"traj_gen": {"seed": 3, "z_center": 8.0}})  # type: ignore[dict-item]
    start = _node_params(as_text)["quad_sim"]["initial_state"]
    assert start == _node_params(as_values)["quad_sim"]["initial_state"]
    assert start != _node_params(FlightSpec(trajectory="random"))["quad_sim"]["initial_state"]  # the options count


@pytest.mark.parametrize(
    "kwargs, option, words",
    [
        ({"vehicle": "nope"}, "--vehicle", "unknown vehicle 'nope'"),
        ({"vehicle": "/no/such/vehicle.yaml"}, "--vehicle", "/no/such/vehicle.yaml"),
        ({"plant": "gazebo"}, "--plant", "--plant 'gazebo': unknown plant; known: builtin, rotorpy"),
        ({"plant": "rotorpy"}, "--vehicle", "rotorpy.motor_lag:=false"),  # the paper vehicle has no motor lag
        ({"rate_hz": 30.0}, "--rate-hz", "not a whole number"),
        ({"rate_hz": 400.0}, "--rate-hz", "integration step"),
        ({"rate_hz": 5000.0}, "--rate-hz", "[1, 1000]"),
    ],
)
def test_a_vehicle_plant_or_rate_that_cannot_fly_is_refused_by_option(kwargs, option, words) -> None:
    from nnmpc_controller.errors import FlightSpecError

    with pytest.raises(FlightSpecError) as info:
        FlightSpec(**kwargs).validate()
    assert info.value.option == option and words in str(info.value)


def test_the_paper_vehicle_flies_on_rotorpy_without_motor_lag() -> None:
    FlightSpec(plant="rotorpy", params={"quad_sim": {"rotorpy.motor_lag": "false"}}).validate()


def test_one_rate_and_one_vehicle_reach_every_node_and_the_bag() -> None:
    from nnmpc_controller.tools.launcher import _node_params
    from quad_common import load_vehicle

    spec = FlightSpec(trajectory="circle", controller="geometric", vehicle="hummingbird", rate_hz=100.0)
    spec.validate()
    nodes = _node_params(spec)
    assert nodes["quad_sim"]["rate_hz"] == 100.0 and nodes["quad_sim"]["vehicle"] == "hummingbird"
    assert nodes["nnmpc_controller"]["dt"] == 0.01 and nodes["nnmpc_controller"]["vehicle"] == "hummingbird"
    assert nodes["traj_gen"]["dt"] == 0.01 and nodes["traj_gen"]["horizon"] == 50  # 0.5 s of reference
    assert _node_params(FlightSpec())["traj_gen"]["horizon"] == 20  # the paper's N at 10 Hz
    meta = dict(entry.split("=", 1) for entry in nodes["recorder"]["metadata"])
    assert meta["vehicle_hash"] == load_vehicle("hummingbird").content_hash() and meta["rate_hz"] == "100.0"
    assert meta["plant"] == "builtin" and meta["controller"] == "geometric"
