"""quad_sim: quadrotor plant (Newton-Euler + aerodynamics) and its ROS 2 node.

Public API: the dynamics function shared by the simulator, the nominal model
and the tests, the parameters, and the simulator.
"""

from .dynamics import (
    INPUT_NAMES,
    N_INPUT,
    N_STATE,
    STATE_NAMES,
    dynamics_equations,
    euler_rate_matrix,
    hover_state,
    mix,
    mixer_matrix,
    rk4_step,
    rotation_matrix,
    state_derivative,
    unmix,
)
from .params import InvalidParameterError, QuadParams
from .simulator import CommandCheck, SimConfig, SimulationError, Simulator, check_command

__all__ = [
    "INPUT_NAMES",
    "N_INPUT",
    "N_STATE",
    "STATE_NAMES",
    "CommandCheck",
    "InvalidParameterError",
    "QuadParams",
    "SimConfig",
    "SimulationError",
    "Simulator",
    "check_command",
    "dynamics_equations",
    "euler_rate_matrix",
    "hover_state",
    "mix",
    "mixer_matrix",
    "rk4_step",
    "rotation_matrix",
    "state_derivative",
    "unmix",
]
