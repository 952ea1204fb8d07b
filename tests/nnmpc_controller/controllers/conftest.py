"""Vehicles the controller tests fly besides the paper's: RotorPy's Hummingbird and one whose hover is uneven."""

from __future__ import annotations

from importlib import resources

import pytest
import yaml

from quad_common import QuadParams, Vehicle, load_vehicle
from quad_common.vehicle import vehicle_from_mapping


def offset_vehicle() -> Vehicle:
    """The Hummingbird with its centre of mass 2 cm behind the rotors' centre: the rear rotors carry more.

    Its hover input is uneven, (1.0222, 1.0222, 1.4303, 1.4303) N, so a per-rotor hover and a scalar one differ.
    """
    data = yaml.safe_load((resources.files("quad_common") / "vehicles" / "hummingbird.yaml").read_text())
    data["name"] = "hummingbird-offset"
    for rotor in data["rotors"]:
        rotor["position"][0] += 0.02
    return vehicle_from_mapping(data)


@pytest.fixture(scope="session")
def hummingbird() -> QuadParams:
    return load_vehicle("hummingbird").to_quad_params()


@pytest.fixture(scope="session")
def offset() -> Vehicle:
    return offset_vehicle()
