"""RotorPy's dynamics as a controller's model, against this project's equations and RotorPy's own plant."""

from __future__ import annotations

import numpy as np
import pytest

from nnmpc_controller.control.models import PhysicsModel
from nnmpc_controller.control.rotorpy_model import RotorPyModel
from nnmpc_controller.controllers import ControllerOptions, make_controller
from quad_common import load_vehicle, state_derivative
from quad_sim.rotorpy_plant import RotorPyConfig, RotorPyPlant
from quad_sim.simulator import SimConfig

VEHICLE = load_vehicle("hummingbird")
PARAMS = VEHICLE.to_quad_params()


def _samples(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.zeros((n, 12))
    x[:, 0:3] = rng.normal(0.0, 2.0, (n, 3))
    x[:, 3:6] = rng.uniform(-0.5, 0.5, (n, 3))
    x[:, 6:9] = rng.normal(0.0, 3.0, (n, 3))
    x[:, 9:12] = rng.normal(0.0, 1.0, (n, 3))
    u = rng.uniform(0.3, 10.0, (n, 4))
    return x, u


def test_without_aerodynamics_it_is_this_project_s_rigid_body():
    x, u = _samples(20)
    model = RotorPyModel(VEHICLE, PARAMS, aero=False)
    np.testing.assert_allclose(model.f(x, u), state_derivative(x, u, PARAMS.aero_off), rtol=1e-9, atol=1e-9)


def test_with_aerodynamics_it_is_rotorpy_s_plant_in_still_air():
    x, u = _samples(5, seed=1)
    model = RotorPyModel(VEHICLE, PARAMS)
    for xi, ui in zip(x, u):
        plant = RotorPyPlant(VEHICLE, PARAMS, SimConfig(), xi, RotorPyConfig())
        accelerations = plant.accelerations(ui, wind=np.zeros(3))  # RotorPy's own path, from the plant's state
        np.testing.assert_allclose(model.f(xi, ui)[6:12], accelerations, rtol=1e-12, atol=1e-12)
    # ... and the drag is really there: it differs from the rigid body at speed
    assert np.abs(model.f(x, u) - RotorPyModel(VEHICLE, PARAMS, aero=False).f(x, u))[:, 6:9].max() > 1e-2


def test_jacobians_match_the_rigid_body_s_and_the_batch_shape():
    x, u = _samples(4, seed=2)
    a, b = RotorPyModel(VEHICLE, PARAMS, aero=False).jacobians(x, u)
    a_ref, b_ref = PhysicsModel(PARAMS.aero_off).jacobians(x, u)
    assert a.shape == (4, 12, 12) and b.shape == (4, 12, 4)
    np.testing.assert_allclose(a, a_ref, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(b, b_ref, rtol=1e-6, atol=1e-6)


def test_mpc_oracle_on_the_rotorpy_plant_flies_rotorpy_s_model():
    ctrl = make_controller("mpc-oracle", PARAMS, 0.01, ControllerOptions(vehicle=VEHICLE, plant="rotorpy"))
    assert isinstance(ctrl.model, RotorPyModel) and ctrl.config.linearisation == "current"
    builtin = make_controller("mpc-oracle", PARAMS, 0.01, ControllerOptions(vehicle=VEHICLE))
    assert isinstance(builtin.model, PhysicsModel)


@pytest.mark.parametrize("name", ["x", "u"])
def test_broadcasting_one_input_over_many_states(name):
    x, u = _samples(3, seed=3)
    model = RotorPyModel(VEHICLE, PARAMS)
    if name == "x":
        np.testing.assert_allclose(model.f(x, u[0]), np.array([model.f(xi, u[0]) for xi in x]), rtol=0, atol=0)
    else:
        np.testing.assert_allclose(model.f(x[0], u), np.array([model.f(x[0], ui) for ui in u]), rtol=0, atol=0)
