"""Vehicle descriptions against exact answers: the paper's vehicle is today's QuadParams, RotorPy's sets are
RotorPy's numbers, and every bad file is refused with an error that names the file and the field."""

from __future__ import annotations

import copy
import dataclasses
import math
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import yaml

from quad_common import VEHICLES, QuadParams, Vehicle, VehicleError, load_vehicle, mixer_matrix, state_derivative
from quad_common.errors import InvalidParameterError, NnmpcError
from quad_common.vehicle import DOCUMENT, IN_MEMORY, vehicle_from_mapping

PACKAGED = Path(str(resources.files("quad_common") / "vehicles"))


def _paper_dict() -> dict:
    return yaml.safe_load((PACKAGED / "paper.yaml").read_text())


def _write(tmp_path: Path, data, name: str = "vehicle.yaml") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return path


# --- the paper's vehicle is today's vehicle ---------------------------------------------------------------------


def test_paper_is_todays_quad_params():
    assert load_vehicle("paper").to_quad_params() == QuadParams()
    assert load_vehicle().name == "paper"  # the default


def test_paper_mixer_is_the_dynamics_mixer():
    np.testing.assert_allclose(load_vehicle("paper").mixer(), mixer_matrix(QuadParams()), rtol=0, atol=1e-15)


def test_paper_hover_input_is_4_905():
    hover = load_vehicle("paper").hover_input()
    assert hover.shape == (4,)
    np.testing.assert_allclose(hover, 2.0 * 9.81 / 4.0, rtol=0, atol=1e-12)
    assert hover[0] == pytest.approx(4.905, abs=1e-12)


def test_paper_hash_is_pinned():
    # A model artifact carries this hash; it must not move between runs, machines or Python versions.
    assert load_vehicle("paper").content_hash() == "4f9ec66dc127b9dd7f2b9bbcdc785a1039e68d807929b405c51eccad1cee982e"


# --- RotorPy's published sets ------------------------------------------------------------------------------------


def test_hummingbird_matches_design_9():
    v = load_vehicle("hummingbird")
    assert v.mass == 0.5 and v.inertia[0][0] == 3.65e-3
    assert v.input_quantity == "omega" and (v.u_min, v.u_max) == (0.0, 1500.0)
    assert v.motor_time_constant == 0.005
    assert [r.thrust_coefficient for r in v.rotors] == [5.57e-6] * 4
    assert [-r.spin for r in v.rotors] == [1, -1, 1, -1]  # RotorPy's rotor_directions
    angles = [math.degrees(math.atan2(r.position[1], r.position[0])) for r in v.rotors]
    np.testing.assert_allclose(angles, [45.0, -45.0, -135.0, 135.0], rtol=0, atol=1e-12)
    arms = [math.hypot(r.position[0], r.position[1]) for r in v.rotors]
    np.testing.assert_allclose(arms, 0.17, rtol=1e-10)
    assert all(r.position[2] == 0.0 for r in v.rotors)


def test_hummingbird_hover_speed_from_mass_gravity_and_k():
    v = load_vehicle("hummingbird")
    exact = math.sqrt(v.mass * v.gravity / (4.0 * v.rotors[0].thrust_coefficient))
    np.testing.assert_allclose(v.hover_input(), exact, rtol=1e-14)
    assert exact == pytest.approx(469.2, abs=0.05)
    assert v.rotors[0].thrust_coefficient * exact**2 == pytest.approx(0.5 * 9.81 / 4, rel=1e-14)  # ≈ 1.23 N
    assert v.rotors[0].thrust_coefficient * v.u_max**2 == pytest.approx(12.5, abs=0.05)  # max rotor force, DESIGN.md §9


def test_hummingbird_rotorpy_params_are_rotorpys():
    # rotorpy.vehicles.hummingbird_params.quad_params of rotorpy==3.0.0, less rotor_radius (unused by its dynamics)
    d, c = 0.17, 0.70710678118
    expected = {
        "mass": 0.500,
        "Ixx": 3.65e-3,
        "Iyy": 3.68e-3,
        "Izz": 7.03e-3,
        "Ixy": 0.0,
        "Iyz": 0.0,
        "Ixz": 0.0,
        "num_rotors": 4,
        "rotor_directions": [1, -1, 1, -1],
        "rI": [0, 0, 0],
        "c_Dx": 0.5e-2,
        "c_Dy": 0.5e-2,
        "c_Dz": 1e-2,
        "k_eta": 5.57e-06,
        "k_m": 1.36e-07,
        "k_d": 1.19e-04,
        "k_z": 2.32e-04,
        "k_h": 3.39e-3,
        "k_flap": 0.0,
        "tau_m": 0.005,
        "rotor_speed_min": 0,
        "rotor_speed_max": 1500,
        "motor_noise_std": 0.0,
        "k_w": 1,
        "k_v": 10,
        "kp_att": 544,
        "kd_att": 46.64,
    }
    ours = load_vehicle("hummingbird").to_rotorpy_params()
    positions = ours.pop("rotor_pos")
    assert list(positions) == ["r1", "r2", "r3", "r4"]
    for key, sx, sy in (("r1", 1, 1), ("r2", 1, -1), ("r3", -1, -1), ("r4", -1, 1)):
        assert np.array_equal(positions[key], d * np.array([sx * c, sy * c, 0]))
    assert set(ours) == set(expected)
    for key, value in expected.items():
        assert np.array_equal(np.asarray(ours[key]), np.asarray(value)), key


def test_crazyflie_numbers_are_rotorpys():
    v = load_vehicle("crazyflie")
    assert (v.mass, v.inertia[0][0], v.inertia[1][1], v.inertia[2][2]) == (0.03, 1.43e-5, 1.43e-5, 2.89e-5)
    assert (v.u_min, v.u_max, v.motor_time_constant) == (0.0, 2500.0, 0.072)
    assert {(r.thrust_coefficient, r.yaw_moment_coefficient) for r in v.rotors} == {(2.3e-08, 7.8e-10)}
    assert v.aerodynamics.rotorpy is not None and (v.aerodynamics.rotorpy.k_d, v.aerodynamics.rotorpy.k_z) == (
        10.2506e-07,
        7.553e-07,
    )
    np.testing.assert_allclose([math.hypot(*r.position[:2]) for r in v.rotors], 0.043, rtol=1e-10)
    np.testing.assert_allclose(v.hover_input(), math.sqrt(0.03 * 9.81 / (4 * 2.3e-08)), rtol=1e-14)


def test_rotorpy_yaw_moment_is_minus_spin():
    # RotorPy: M_z = rotor_directions_i k_m omega_i^2; ours: tau_z = -spin_i c_i omega_i^2.
    v = load_vehicle("hummingbird")
    directions = v.to_rotorpy_params()["rotor_directions"]
    np.testing.assert_array_equal(v.mixer()[3], directions * 1.36e-07)
    omega = np.array([400.0, 450.0, 500.0, 550.0])
    assert v.mixer()[3] @ v.input_to_allocation(omega) == pytest.approx(
        1.36e-07 * (400.0**2 - 450.0**2 + 500.0**2 - 550.0**2), rel=1e-14
    )


def test_omega_inputs_allocate_in_omega_squared():
    v = load_vehicle("hummingbird")
    omega = np.array([100.0, 200.0, 300.0, 400.0])
    np.testing.assert_array_equal(v.input_to_allocation(omega), omega**2)
    np.testing.assert_array_equal(v.allocation_to_input(omega**2), omega)
    paper = load_vehicle("paper")
    np.testing.assert_array_equal(paper.input_to_allocation(omega), omega)


# --- every shipped file, paths, hashes ----------------------------------------------------------------------------


def test_vehicles_lists_exactly_the_shipped_files():
    assert sorted(VEHICLES) == sorted(p.stem for p in PACKAGED.glob("*.yaml"))


@pytest.mark.parametrize("name", VEHICLES)
def test_every_shipped_file_loads_with_a_stable_hash(name):
    v = load_vehicle(name)
    assert v.name == name and v.source.strip()
    assert v.content_hash() == load_vehicle(name).content_hash()
    assert int(np.linalg.matrix_rank(v.mixer())) == 4


def test_a_file_given_by_path_loads(tmp_path):
    path = _write(tmp_path, (PACKAGED / "paper.yaml").read_text(), "mine.yaml")
    assert load_vehicle(str(path)) == load_vehicle("paper")
    assert load_vehicle(path) == load_vehicle("paper")
    other = _write(tmp_path, (PACKAGED / "paper.yaml").read_text(), "no_suffix")
    assert load_vehicle(str(other)).content_hash() == load_vehicle("paper").content_hash()


def test_hash_ignores_key_order_number_spelling_and_source(tmp_path):
    base = load_vehicle("paper").content_hash()
    data = _paper_dict()
    reordered = dict(reversed(list(data.items())))
    reordered["rotors"] = [dict(reversed(list(r.items()))) for r in data["rotors"]]
    reordered["source"] = "another citation"
    reordered["mass"] = 2  # an int
    assert load_vehicle(_write(tmp_path, reordered)).content_hash() == base


@pytest.mark.parametrize(
    "change",
    [("mass", 2.0000001), ("name", "paper2"), ("input_quantity", "thrust"), ("motor_time_constant", 0.001)],
)
def test_hash_changes_when_one_number_changes(tmp_path, change):
    data = _paper_dict()
    key, value = change
    data[key] = value
    if key == "input_quantity":  # a thrust input needs k = 1 N/N; the paper's k is 1 already
        data["u_max"] = 9.0
    assert load_vehicle(_write(tmp_path, data)).content_hash() != load_vehicle("paper").content_hash()


def test_hash_changes_with_one_rotor_number(tmp_path):
    data = _paper_dict()
    data["rotors"][2]["yaw_moment_coefficient"] = 0.21
    assert load_vehicle(_write(tmp_path, data)).content_hash() != load_vehicle("paper").content_hash()


# --- bad input --------------------------------------------------------------------------------------------------


def _set(data: dict, dotted: str, value) -> None:
    """Set data[a][b][i]... from "a.b[i]"; value _DELETE removes the key."""
    parts = dotted.replace("]", "").replace("[", ".").split(".")
    target = data
    for part in parts[:-1]:
        target = target[int(part)] if part.isdigit() else target[part]
    last = int(parts[-1]) if parts[-1].isdigit() else parts[-1]
    if value is _DELETE:
        del target[last]
    else:
        target[last] = value


_DELETE = object()
_COLLINEAR = [[0.3, 0.0, 0.0], [0.1, 0.0, 0.0], [-0.1, 0.0, 0.0], [-0.3, 0.0, 0.0]]

BAD = [
    # (what, dotted key, new value, field named by the error)
    ("missing field", "mass", _DELETE, "mass"),
    ("missing rotor field", "rotors[1].spin", _DELETE, "rotors[1].spin"),
    ("missing aero field", "aerodynamics.A_k", _DELETE, "aerodynamics.A_k"),
    ("unknown field", "colour", "red", "colour"),
    ("unknown rotor field", "rotors[0].diameter", 0.2, "rotors[0].diameter"),
    ("wrong type", "mass", "heavy", "mass"),
    ("exponent read as text", "mass", "2e0", "mass"),
    ("bool for a number", "gravity", True, "gravity"),
    ("wrong type rotors", "rotors", {"a": 1}, "rotors"),
    ("wrong type position", "rotors[3].position", [0.0, 0.25], "rotors[3].position"),
    ("wrong type inertia", "inertia", 1.2, "inertia"),
    ("zero mass", "mass", 0.0, "mass"),
    ("negative mass", "mass", -2.0, "mass"),
    ("zero gravity", "gravity", 0.0, "gravity"),
    ("infinite mass", "mass", float("inf"), "mass"),
    ("nan inertia", "inertia[0][0]", float("nan"), "inertia[0][0]"),
    ("nan position", "rotors[1].position[0]", float("nan"), "rotors[1].position[0]"),
    ("non-symmetric inertia", "inertia[0][1]", 0.1, "inertia"),
    ("singular inertia", "inertia[2][2]", 0.0, "inertia"),
    ("indefinite inertia", "inertia[2][2]", -2.3, "inertia"),
    ("three rotors", "rotors[3]", _DELETE, "rotors"),
    ("spin 2", "rotors[2].spin", 2, "rotors[2].spin"),
    ("spin 0", "rotors[0].spin", 0, "rotors[0].spin"),
    ("spin float", "rotors[0].spin", 1.0, "rotors[0].spin"),
    ("zero thrust coefficient", "rotors[1].thrust_coefficient", 0.0, "rotors[1].thrust_coefficient"),
    ("negative yaw coefficient", "rotors[1].yaw_moment_coefficient", -0.2, "rotors[1].yaw_moment_coefficient"),
    ("u_max = u_min", "u_max", 0.0, "u_max"),
    ("u_max < u_min", "u_max", -1.0, "u_max"),
    ("negative squared speed", "u_min", -1.0, "u_min"),
    ("hover above u_max", "u_max", 4.0, "u_max"),
    ("hover below u_min", "u_min", 5.0, "u_min"),
    ("unknown input quantity", "input_quantity", "rpm", "input_quantity"),
    ("negative motor lag", "motor_time_constant", -0.01, "motor_time_constant"),
    ("negative A_k", "aerodynamics.A_k", -0.2, "aerodynamics.A_k"),
    ("empty name", "name", "", "name"),
]


@pytest.mark.parametrize(("what", "key", "value", "field"), BAD, ids=[b[0] for b in BAD])
def test_bad_input_names_the_file_and_the_field(tmp_path, what, key, value, field):
    data = _paper_dict()
    _set(data, key, value)
    path = _write(tmp_path, data)
    with pytest.raises(VehicleError) as info:
        load_vehicle(str(path))
    err = info.value
    assert isinstance(err, NnmpcError) and isinstance(err, ValueError)
    assert err.field == field and err.path == str(path)
    assert str(path) in str(err) and f"'{field}'" in str(err)


def test_exponent_read_as_text_gets_a_hint(tmp_path):
    text = (PACKAGED / "paper.yaml").read_text().replace("mass: 2.0 ", "mass: 2e0 ")
    with pytest.raises(VehicleError, match=r"1\.0e-4") as info:
        load_vehicle(_write(tmp_path, text))
    assert info.value.field == "mass"


@pytest.mark.parametrize(
    ("text", "field"),
    [("name: [unclosed\n", DOCUMENT), ("- a list\n- not a mapping\n", DOCUMENT), ("", DOCUMENT)],
)
def test_malformed_yaml_is_refused(tmp_path, text, field):
    path = _write(tmp_path, text)
    with pytest.raises(VehicleError) as info:
        load_vehicle(path)
    assert info.value.field == field and str(path) in str(info.value)


def test_a_key_given_twice_is_refused(tmp_path):
    text = (PACKAGED / "paper.yaml").read_text() + "mass: 3.0\n"
    with pytest.raises(VehicleError) as info:
        load_vehicle(_write(tmp_path, text))
    assert info.value.field == "mass" and "twice" in info.value.reason


def test_a_missing_file_is_refused(tmp_path):
    path = tmp_path / "absent.yaml"
    with pytest.raises(VehicleError) as info:
        load_vehicle(path)
    assert info.value.field == DOCUMENT and info.value.path == str(path)


def test_an_unknown_vehicle_name_lists_the_known_ones():
    with pytest.raises(VehicleError) as info:
        load_vehicle("hummingbrid")
    assert info.value.field == "name" and info.value.path == "hummingbrid"
    assert all(name in str(info.value) for name in VEHICLES)


@pytest.mark.parametrize(
    ("what", "edit"),
    [
        ("collinear rotors", lambda d: [r.__setitem__("position", p) for r, p in zip(d["rotors"], _COLLINEAR)]),
        ("all spin the same way", lambda d: [r.__setitem__("spin", 1) for r in d["rotors"]]),
        ("no yaw moment", lambda d: [r.__setitem__("yaw_moment_coefficient", 0.0) for r in d["rotors"]]),
    ],
)
def test_a_mixer_of_rank_below_4_is_refused(tmp_path, what, edit):
    data = _paper_dict()
    edit(data)
    path = _write(tmp_path, data)
    with pytest.raises(VehicleError, match="rank 3") as info:
        load_vehicle(path)
    assert info.value.field == "rotors" and str(path) in str(info.value)


def test_a_record_built_in_code_is_checked_too():
    paper = load_vehicle("paper")
    bad_rotor = dataclasses.replace(paper.rotors[0], spin=3)
    with pytest.raises(VehicleError) as info:
        dataclasses.replace(paper, rotors=(bad_rotor, *paper.rotors[1:]))
    assert info.value.field == "rotors[0].spin" and info.value.path == IN_MEMORY


# --- other structures ---------------------------------------------------------------------------------------------


def test_thrust_inputs_hover_at_a_quarter_of_the_weight(tmp_path):
    data = _paper_dict()
    data["input_quantity"] = "thrust"
    v = vehicle_from_mapping(data)
    np.testing.assert_allclose(v.hover_input(), 2.0 * 9.81 / 4, rtol=1e-15)
    data["rotors"][0]["thrust_coefficient"] = 2.0
    with pytest.raises(VehicleError) as info:
        vehicle_from_mapping(data, path="inline")
    assert info.value.field == "rotors[0].thrust_coefficient" and info.value.path == "inline"


def test_six_rotors_hover_by_least_norm():
    data = _paper_dict()
    data["rotors"] = [
        {
            "position": [0.25 * math.cos(a), 0.25 * math.sin(a), 0.0],
            "spin": (-1) ** i,
            "thrust_coefficient": 1.0,
            "yaw_moment_coefficient": 0.2,
        }
        for i, a in enumerate(np.arange(6) * math.pi / 3)
    ]
    v = vehicle_from_mapping(data)
    np.testing.assert_allclose(v.hover_input(), 2.0 * 9.81 / 6, rtol=1e-12)
    np.testing.assert_allclose(v.mixer() @ v.hover_allocation(), [2.0 * 9.81, 0, 0, 0], atol=1e-12)
    with pytest.raises(VehicleError) as info:
        v.to_quad_params()
    assert info.value.field == "rotors"


def _paper_with(**changes) -> Vehicle:
    data = _paper_dict()
    data.update(changes)
    return vehicle_from_mapping(data)


_OTHER_STRUCTURES = {
    "hummingbird": lambda: load_vehicle("hummingbird"),
    "crazyflie": lambda: load_vehicle("crazyflie"),
    "motor lag": lambda: _paper_with(motor_time_constant=0.01),
    "products of inertia": lambda: _paper_with(inertia=[[1.2, 0.1, 0.0], [0.1, 1.2, 0.0], [0.0, 0.0, 2.3]]),
    "a moved rotor": lambda: _paper_with(
        rotors=[
            dict(r, position=[p * 0.7 for p in r["position"]]) if i == 2 else r
            for i, r in enumerate(_paper_dict()["rotors"])
        ]
    ),
    "flipped spins": lambda: _paper_with(rotors=[dict(r, spin=-r["spin"]) for r in _paper_dict()["rotors"]]),
    "one stronger rotor": lambda: _paper_with(
        rotors=[dict(r, thrust_coefficient=1.1) if i == 3 else r for i, r in enumerate(_paper_dict()["rotors"])]
    ),
}


@pytest.mark.parametrize("what", sorted(_OTHER_STRUCTURES))
def test_any_four_rotor_vehicle_flies_on_its_own_mixer(what):
    v = _OTHER_STRUCTURES[what]()
    p = v.to_quad_params()
    commanded = v.commanded()
    assert p.vehicle == v.name and p.input_quantity == commanded.input_quantity
    if what == "motor lag":  # motor lag is the plant's, not the nominal model's: still the paper's equations
        assert p.mixer is None
        return
    np.testing.assert_array_equal(mixer_matrix(p), commanded.mixer())
    np.testing.assert_allclose(p.inertia_matrix(), commanded.inertia_matrix(), rtol=0, atol=0)
    # The hover input is an equilibrium of the one dynamics function: zero acceleration, zero angular acceleration.
    s_dot = state_derivative(np.zeros(12), np.array(p.hover_u), p.aero_off)
    np.testing.assert_allclose(s_dot, 0.0, atol=1e-12 * max(1.0, p.m * p.g))


def test_rotor_speed_inputs_are_commanded_as_rotor_thrust():
    v = load_vehicle("hummingbird")
    assert v.input_quantity == "omega"
    c = v.commanded()
    k_eta, k_m = 5.57e-06, 1.36e-07
    assert c.input_quantity == "thrust" and (c.u_min, c.u_max) == (0.0, k_eta * 1500.0**2)
    assert all(r.thrust_coefficient == 1.0 and r.yaw_moment_coefficient == k_m / k_eta for r in c.rotors)
    # The same wrench for the same rotor speeds: M_thrust f = M_omega omega^2 with f = k_eta omega^2.
    omega = np.array([400.0, 450.0, 500.0, 550.0])
    np.testing.assert_allclose(c.mixer() @ (k_eta * omega**2), v.mixer() @ omega**2, rtol=1e-13)
    np.testing.assert_allclose(v.to_quad_params().hover_u, k_eta * 469.1**2, rtol=1e-3)  # DESIGN.md §9: ~1.23 N


@pytest.mark.parametrize(
    ("vehicle", "field"),
    [
        (lambda: _paper_with(mass=150.0, u_max=1000.0), "mass"),  # beyond QuadParams' range for m
    ],
)
def test_to_quad_params_names_what_cannot_be_flown(vehicle, field):
    v = vehicle()
    with pytest.raises(VehicleError) as info:
        v.to_quad_params()
    assert info.value.field == field


def test_physical_overrides_of_a_mixer_vehicle_refuse_k_l_b():
    p = load_vehicle("hummingbird").to_quad_params()
    assert p.with_overrides({"m": 0.6}).m == 0.6
    assert p.with_overrides({"k": p.k}) is p  # an equal value is no change
    for name in ("k", "l", "b"):
        with pytest.raises(InvalidParameterError) as info:
            p.with_overrides({name: 2.0 * getattr(p, name)})
        assert info.value.name == name and "hummingbird" in str(info.value)


def test_to_rotorpy_params_needs_a_motor_lag():
    with pytest.raises(VehicleError) as info:
        load_vehicle("paper").to_rotorpy_params()
    assert info.value.field == "motor_time_constant"
    params = _paper_with(motor_time_constant=0.01).to_rotorpy_params()
    assert (params["rotor_speed_min"], params["rotor_speed_max"]) == (0.0, 3.0)  # sqrt of the omega^2 limits
    assert params["rotor_directions"].tolist() == [-1, 1, -1, 1]


def test_to_rotorpy_params_for_a_controller_takes_a_vehicle_without_motor_lag():
    """``motor_model=False`` (RotorPy's SE3Control never reads tau_m): the paper's dict, tau_m = 0, all else alike."""
    lagless = load_vehicle("paper").to_rotorpy_params(motor_model=False)
    lagged = _paper_with(motor_time_constant=0.01).to_rotorpy_params()
    assert lagless["tau_m"] == 0.0 and lagged["tau_m"] == 0.01
    assert lagless.keys() == lagged.keys()
    for key in lagless.keys() - {"tau_m", "rotor_pos"}:
        assert np.array_equal(lagless[key], lagged[key]), key
    for key, position in lagged["rotor_pos"].items():
        assert np.array_equal(lagless["rotor_pos"][key], position)
    hummingbird = load_vehicle("hummingbird")
    assert hummingbird.to_rotorpy_params(motor_model=False)["tau_m"] == hummingbird.to_rotorpy_params()["tau_m"]
    with pytest.raises(VehicleError) as info:  # the other RotorPy requirements still hold
        _paper_with(input_quantity="thrust", u_max=9.0).to_rotorpy_params(motor_model=False)
    assert info.value.field == "input_quantity"


def test_loading_never_mutates_the_parsed_document():
    data = _paper_dict()
    before = copy.deepcopy(data)
    vehicle_from_mapping(data)
    assert data == before
