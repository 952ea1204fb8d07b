"""fly_closed_loop flies a plant it is given: the RotorPy plant's flight is the plant's own, tick for tick."""

from __future__ import annotations

import numpy as np

from nnmpc_controller.analysis.harness import fly_closed_loop
from nnmpc_controller.controllers import ControlOutput
from quad_common.vehicle import load_vehicle
from quad_sim.rotorpy_plant import RotorPyConfig, RotorPyPlant
from quad_sim.simulator import SimConfig
from traj_gen import make_trajectory

START = np.r_[0.0, 0.0, 1.0, np.zeros(9)]
WINDY = RotorPyConfig(wind="constant", wind_velocity=(2.0, -1.0, 0.0))


class _Fixed:
    """A controller that always commands the same per-rotor inputs."""

    name = "fixed"

    def __init__(self, u: np.ndarray) -> None:
        self.u = u

    def reset(self) -> None:
        pass

    def compute(self, state: np.ndarray, reference: object) -> ControlOutput:
        return ControlOutput(u=self.u.copy())


def test_a_given_plant_is_the_one_flown():
    params = load_vehicle("hummingbird").to_quad_params()
    u = np.array(params.hover_u) * np.array([1.02, 0.99, 1.01, 0.98])
    plant = RotorPyPlant.from_vehicle("hummingbird", params, SimConfig(), START, WINDY)
    flight = fly_closed_loop(_Fixed(u), make_trajectory("hover"), 0.2, params, dt=0.01, plant=plant)
    twin = RotorPyPlant.from_vehicle("hummingbird", params, SimConfig(), START, WINDY)
    want = []
    for _ in range(20):
        want.append(twin.state.copy())
        twin.step(u, 0.01)
    assert np.array_equal(flight.states, np.array(want)) and np.array_equal(plant.state, twin.state)
    assert flight.states[-1, 6] > 0.0  # the wind's drag, which the builtin plant does not have
