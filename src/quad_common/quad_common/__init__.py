"""quad_common: what the simulator, the trajectory generator and the controller all need.

The one dynamics function (:func:`state_derivative`, Newton-Euler plus the
paper's aerodynamics) with its kinematics, the vehicle parameters, the
state <-> message conversions, the reference horizon and the rclpy helpers of
every node. The controller depends on this package alone, never on the
simulator, so it installs and runs on a vehicle that has no ``quad_sim``.
No module here imports rclpy at import time.
"""

from quad_common.dynamics import (
    INPUT_NAMES,
    N_INPUT,
    N_STATE,
    STATE_NAMES,
    dynamics_equations,
    hover_state,
    mix,
    mixer_matrix,
    rk4_step,
    rk4_step_floats,
    rotation_matrix,
    state_derivative,
    unmix,
)
from quad_common.errors import ConfigError, HorizonError, InvalidParameterError, NnmpcError, StartupError, VehicleError
from quad_common.horizon import Horizon, HorizonPoint, horizon_to_msg, msg_to_horizon
from quad_common.kinematics import (
    euler_rate_matrix,
    euler_rates,
    euler_rates_factored,
    euler_rates_from_trig,
    euler_rates_hessian,
    euler_rates_jacobian,
    euler_rates_of,
)
from quad_common.params import HORIZON_STEPS, PHYSICAL_PARAM_SPECS, TICK_S, ParamSpec, QuadParams
from quad_common.vehicle import DEFAULT_VEHICLE, VEHICLES, Rotor, Vehicle, load_vehicle, vehicle_params

__all__ = [
    "DEFAULT_VEHICLE",
    "HORIZON_STEPS",
    "INPUT_NAMES",
    "N_INPUT",
    "N_STATE",
    "PHYSICAL_PARAM_SPECS",
    "STATE_NAMES",
    "TICK_S",
    "VEHICLES",
    "ConfigError",
    "Horizon",
    "HorizonError",
    "HorizonPoint",
    "InvalidParameterError",
    "NnmpcError",
    "ParamSpec",
    "QuadParams",
    "Rotor",
    "StartupError",
    "Vehicle",
    "VehicleError",
    "dynamics_equations",
    "euler_rate_matrix",
    "euler_rates",
    "euler_rates_factored",
    "euler_rates_from_trig",
    "euler_rates_hessian",
    "euler_rates_jacobian",
    "euler_rates_of",
    "horizon_to_msg",
    "hover_state",
    "load_vehicle",
    "mix",
    "mixer_matrix",
    "msg_to_horizon",
    "rk4_step",
    "rk4_step_floats",
    "rotation_matrix",
    "state_derivative",
    "unmix",
    "vehicle_params",
]
