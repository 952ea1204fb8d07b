"""The controller's and the recorder's shipped parameter files are their declarations, and load through rcl."""

from __future__ import annotations

from functools import partial

from rclpy.parameter import Parameter

from nnmpc_controller.nodes.controller import ControllerNode
from nnmpc_controller.nodes.recorder import RecorderNode
from params_file_check import assert_file_is_the_declarations, value_from_a_params_file


def test_the_controller_file_is_its_declared_parameters_and_defaults(rclpy_context):
    assert_file_is_the_declarations("nnmpc_controller", ControllerNode)


def test_the_recorder_file_is_its_declared_parameters_and_defaults(rclpy_context, tmp_path):
    make = partial(RecorderNode, parameter_overrides=[Parameter("bag_path", value=str(tmp_path / "a.mcap"))])
    assert_file_is_the_declarations("recorder", make, overridden=("bag_path",))  # required: no default to start


def test_a_controller_started_with_params_file_takes_its_values(tmp_path):
    got = value_from_a_params_file(
        "nnmpc_controller",
        ControllerNode,
        tmp_path,
        {"mpc.q_velocity": 1.5},
        "mpc.q_velocity",
    )
    assert got == 1.5


def test_a_recorder_started_with_params_file_takes_its_values(tmp_path):
    bag = str(tmp_path / "b.mcap")
    got = value_from_a_params_file("recorder", RecorderNode, tmp_path, {"bag_path": bag}, "bag_path")
    assert got == bag


def _viz_on_any_port(**kwargs):
    from nnmpc_controller.nodes.viz import VizNode

    overrides = [*kwargs.pop("parameter_overrides", []), Parameter("port", value=0)]
    node = VizNode(parameter_overrides=overrides, **kwargs)
    node.server.stop()  # the declarations are what is checked; no viewer needed
    return node


def test_the_viz_file_is_its_declared_parameters_and_defaults(rclpy_context):
    assert_file_is_the_declarations("viz", _viz_on_any_port, overridden=("port",))  # any free port here
