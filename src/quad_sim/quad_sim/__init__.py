"""quad_sim: the quadrotor plant's simulator and its ROS 2 node.

The dynamics, parameters and conversions it steps live in ``quad_common``
(shared with the controller); this package adds the integrator loop with
ground, noise and command checks (:class:`Simulator`) and the node.
"""

from quad_sim.simulator import CommandCheck, SimConfig, SimulationError, Simulator, check_command

__all__ = ["CommandCheck", "SimConfig", "SimulationError", "Simulator", "check_command"]
