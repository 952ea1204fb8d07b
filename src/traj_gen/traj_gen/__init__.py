"""traj_gen: reference trajectories by name, and the node that publishes their horizon."""

from .messages import Horizon, HorizonError, horizon_to_msg, msg_to_horizon
from .trajectories import TRAJECTORIES, Trajectory, TrajectoryError, TrajectoryPoint, make_trajectory, sample_horizon

__all__ = [
    "TRAJECTORIES",
    "Horizon",
    "HorizonError",
    "Trajectory",
    "TrajectoryError",
    "TrajectoryPoint",
    "horizon_to_msg",
    "make_trajectory",
    "msg_to_horizon",
    "sample_horizon",
]
