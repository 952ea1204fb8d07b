"""traj_gen: reference trajectories by name, and the node that publishes their horizon.

The horizon message codec is ``quad_common.horizon`` (the controller decodes
what this package encodes, without depending on it).
"""

from traj_gen.trajectories import (
    TRAJECTORIES,
    Trajectory,
    TrajectoryError,
    TrajectoryPoint,
    make_trajectory,
    sample_horizon,
)

__all__ = ["TRAJECTORIES", "Trajectory", "TrajectoryError", "TrajectoryPoint", "make_trajectory", "sample_horizon"]
