"""traj_gen's shipped parameter file is its declarations, and a node started from it takes its values."""

from __future__ import annotations

from params_file_check import assert_file_is_the_declarations, value_from_a_params_file
from traj_gen.node import TrajGenNode


def test_the_parameter_file_is_the_declared_parameters_and_defaults(rclpy_context):
    assert_file_is_the_declarations("traj_gen", TrajGenNode)


def test_a_node_started_with_params_file_takes_its_values(tmp_path):
    assert value_from_a_params_file("traj_gen", TrajGenNode, tmp_path, {"trajectory": "rd3"}, "trajectory") == "rd3"
