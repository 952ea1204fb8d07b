"""`nnmpc fly --params-file`: a user's parameter file checked by name before anything starts, then flown."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from nnmpc_controller.bags.reader import read_flight
from nnmpc_controller.errors import FlightSpecError
from nnmpc_controller.tools.params_files import SHIPPED, read_params_file, shipped_names, yaml_value
from quad_common.params import QuadParams
from resimulation import worst_transition_error

NNMPC = str(Path(sys.executable).parent / "nnmpc")


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(text)
    return path


def test_a_file_becomes_param_entries_nested_names_dotted_and_the_wildcard_on_every_node_that_has_the_name(tmp_path):
    path = _write(
        tmp_path,
        "/quad_sim:\n  ros__parameters:\n    A_k: 0.0\n    initial_state: [0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0]\n"
        "nnmpc_controller:\n  ros__parameters:\n    mpc:\n      q_velocity: 1.5\n      linearisation: current\n"
        "/**:\n  ros__parameters:\n    frame_id: map\n",
    )
    got = read_params_file(path)
    assert got["quad_sim"] == {"A_k": "0.0", "initial_state": "[0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0]", "frame_id": "map"}
    assert got["nnmpc_controller"] == {"mpc.q_velocity": "1.5", "mpc.linearisation": "current"}
    assert got["traj_gen"] == {"frame_id": "map"}  # the nodes that declare frame_id
    assert "recorder" not in got


@pytest.mark.parametrize("value", [0.0, 1.5, -3, True, "rd3", [1.0, 0.0, 0.0], ["a=1", "b=2"], "/quad/odom"])
def test_a_value_survives_the_text_of_a_param_override(value):
    assert yaml.safe_load(yaml_value(value)) == value


@pytest.mark.parametrize(
    "text, message",
    [
        ("quad_sm:\n  ros__parameters:\n    A_k: 0.0\n", "unknown node 'quad_sm'"),
        ("quad_sim:\n  ros__parameters:\n    A_kk: 0.0\n", "node 'quad_sim' has no parameter 'A_kk'"),
        ("/**:\n  ros__parameters:\n    nonsense: 1\n", "node '/**' has no parameter 'nonsense'"),
        ("quad_sim:\n  A_k: 0.0\n", "must hold exactly 'ros__parameters"),
        ("quad_sim: [1, 2\n", "not valid YAML"),
        ("- 1\n", "expected 'NODE: {ros__parameters"),
    ],
)
def test_a_bad_file_is_refused_naming_the_node_or_parameter(tmp_path, text, message):
    with pytest.raises(FlightSpecError, match=message.replace("[", r"\[").replace("{", r"\{").replace("*", r"\*")):
        read_params_file(_write(tmp_path, text))


def test_every_shipped_file_is_itself_a_valid_params_file():
    from nnmpc_controller.tools.params_files import shipped_file

    for node in SHIPPED:
        got = read_params_file(shipped_file(node))
        assert set(got) == {node} and set(got[node]) <= shipped_names(node)


def test_the_command_exits_2_on_a_bad_file_before_starting_anything(tmp_path):
    for text, message in (
        ("quad_sim: [1, 2\n", "not valid YAML"),
        ("traj_gen:\n  ros__parameters:\n    trajectroy: rd3\n", "no parameter 'trajectroy'"),
    ):
        out = subprocess.run(
            [NNMPC, "fly", "--params-file", str(_write(tmp_path, text)), "--bag", str(tmp_path / "x.mcap")],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert out.returncode == 2 and message in out.stderr, out.stderr
        assert not (tmp_path / "x.mcap").exists()
    out = subprocess.run([NNMPC, "fly", "--params-file", str(tmp_path / "none.yaml")], capture_output=True, text=True)
    assert out.returncode == 2 and "cannot read" in out.stderr


@pytest.mark.graph
def test_a_flight_flies_the_file_and_param_overrides_it(tmp_path):
    """The file turns the sim's aerodynamics off and its odometry noise up; --param turns the noise off again.

    Every recorded transition is then the drag-free model's to 1e-9: with the default drag it is not, and with
    the file's 0.5 m of noise left on no transition would be."""
    path = _write(tmp_path, "quad_sim:\n  ros__parameters:\n    A_k: 0.0\n    noise_std_position: 0.5\n")
    bag = tmp_path / "f.mcap"
    args = [NNMPC, "fly", "--controller", "geometric", "--duration", "1", "--bag", str(bag), "--quiet"]
    out = subprocess.run(
        [*args, "--params-file", str(path), "--param", "quad_sim:noise_std_position:=0.0"],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    flight = read_flight(bag)

    assert len(flight.t) == 10
    assert worst_transition_error(flight, QuadParams(A_k=0.0)) < 1e-9
    assert worst_transition_error(flight, QuadParams()) > 1e-6


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"quad_sim": {"mass": "-1"}}, "--param quad_sim:mass: node 'quad_sim' has no parameter 'mass'"),
        ({"viz": {"prot": "1"}}, "node 'viz' has no parameter 'prot'; did you mean 'port'?"),
        ({"nnmpc_controller": {"mpc.horizn": "30"}}, "did you mean 'mpc.horizon' or"),
    ],
)
def test_a_misspelt_param_is_refused_naming_it(params, message):
    from nnmpc_controller.tools.launcher import FlightSpec

    with pytest.raises(FlightSpecError, match=re.escape(message)):
        FlightSpec(params=params).validate()


def test_declared_and_ros_builtin_params_are_taken():
    from nnmpc_controller.tools.launcher import FlightSpec

    FlightSpec(params={"quad_sim": {"A_k": "0.0", "use_sim_time": "true"}, "viz": {"port": "9000"}}).validate()


def test_the_command_exits_2_on_a_misspelt_param_before_starting_anything(tmp_path):
    bag = tmp_path / "x.mcap"
    out = subprocess.run(
        [NNMPC, "fly", "--param", "quad_sim:mass:=-1", "--bag", str(bag)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 2 and "node 'quad_sim' has no parameter 'mass'" in out.stderr, out.stderr
    assert not bag.exists() and not bag.with_suffix(".logs").exists()
