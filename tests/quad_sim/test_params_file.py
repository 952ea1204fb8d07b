"""The shipped parameter file and the node's declared defaults are one truth: same names, same values.

A node started with ``--ros-args --params-file`` on it (one value changed) takes the file's values.
"""

from __future__ import annotations

from params_file_check import assert_file_is_the_declarations, value_from_a_params_file
from quad_sim.node import QuadSimNode


def test_the_parameter_file_is_the_declared_parameters_and_defaults(rclpy_context):
    assert_file_is_the_declarations("quad_sim", QuadSimNode)


def test_a_node_started_with_params_file_takes_its_values(tmp_path):
    assert value_from_a_params_file("quad_sim", QuadSimNode, tmp_path, {"A_k": 0.05}, "A_k") == 0.05
