"""The shipped parameter file and the node's declared defaults are one truth: same names, same values."""

from __future__ import annotations

from importlib import resources

import pytest
import yaml

from quad_sim.node import QuadSimNode

ROS_BUILTIN = {"use_sim_time", "start_type_description_service"}  # declared by rclpy on every node


def _shipped() -> dict[str, object]:
    text = resources.files("quad_sim").joinpath("config/quad_sim.yaml").read_text()
    return dict(yaml.safe_load(text)["quad_sim"]["ros__parameters"])


@pytest.fixture
def declared(rclpy_context):
    node = QuadSimNode()
    try:
        yield {name: p.value for name, p in node._parameters.items() if name not in ROS_BUILTIN}
    finally:
        node.destroy_node()


def test_the_parameter_file_names_exactly_the_declared_parameters(declared):
    assert set(_shipped()) == set(declared)


def test_the_parameter_file_carries_the_declared_defaults(declared):
    for name, value in _shipped().items():
        got = declared[name]
        if isinstance(value, list):
            assert list(got) == value, name
        else:
            assert got == value and type(got) is type(value), name
