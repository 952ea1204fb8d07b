"""The controller node's configuration without rclpy: defaults, validation, the update rules and --help."""

from __future__ import annotations

from dataclasses import replace

import pytest

from nnmpc_controller.controllers import CONTROLLERS, MPCConfig
from nnmpc_controller.controllers.cascade_mpc import MPCConfigError
from nnmpc_controller.nodes.controller_config import (
    CONTROLLER_SETTINGS,
    NODE_PARAMETERS,
    ControllerNodeConfig,
    ParameterRejected,
    apply_changes,
    build_controller,
    config_from_values,
    config_id,
    help_requested,
    help_text,
    needs_rebuild,
    parameter_defaults,
    reconfigure,
)
from quad_common import QuadParams
from quad_common.errors import NnmpcError
from quad_common.params import PHYSICAL_PARAM_SPECS
from quad_common.vehicle import load_vehicle

NO_MPC = ("nmpc-node", "nmpc-nominal", "geometric")


def _config(controller: str) -> ControllerNodeConfig:
    return config_from_values({"controller": controller})


def test_the_vehicle_parameter_gives_the_physical_defaults_and_the_mixer():
    hummingbird = load_vehicle("hummingbird").to_quad_params()
    defaults = parameter_defaults("hummingbird")
    assert {s.name: defaults[s.name] for s in PHYSICAL_PARAM_SPECS} == {
        s.name: getattr(hummingbird, s.name) for s in PHYSICAL_PARAM_SPECS
    }
    config = config_from_values({"vehicle": "hummingbird", "controller": "geometric"})
    assert config.vehicle == hummingbird and config.vehicle_name == "hummingbird"
    assert config.options.vehicle == load_vehicle("hummingbird")
    # A physical parameter still overrides; k of a vehicle with its own mixer is refused by name.
    assert config_from_values({"vehicle": "hummingbird", "controller": "geometric", "m": 0.6}).vehicle.m == 0.6
    with pytest.raises(ParameterRejected) as info:
        config_from_values({"vehicle": "hummingbird", "controller": "geometric", "k": 2.0})
    assert info.value.name == "k"
    with pytest.raises(ParameterRejected) as info:
        config_from_values({"vehicle": "no-such-vehicle"})
    assert info.value.name == "vehicle" and "hummingbird" in str(info.value)


def test_the_defaults_are_the_dataclasses_defaults():
    defaults = parameter_defaults()
    assert [s.name for s in NODE_PARAMETERS] == list(defaults)
    assert len(set(defaults)) == len(NODE_PARAMETERS)
    assert config_from_values({}) == ControllerNodeConfig()
    assert ControllerNodeConfig().mpc == MPCConfig()
    assert defaults["mpc.q_position"] == [1.5, 5.0, 5.0] and defaults["mpc.horizon"] == MPCConfig().horizon
    assert {s.name: defaults[s.name] for s in PHYSICAL_PARAM_SPECS} == {
        s.name: getattr(QuadParams(), s.name) for s in PHYSICAL_PARAM_SPECS
    }
    assert defaults["vehicle"] == "paper"
    assert defaults["controller"] == "nnmpc" and defaults["dt"] == 0.1 and defaults["cmd_topic"] == "/quad/rotor_cmd"
    writable = {s.name for s in NODE_PARAMETERS if not s.read_only}
    assert writable == {"odom_timeout_s", "reference_timeout_s", "recover_ticks", "model_path"} | {
        s.name for s in NODE_PARAMETERS if s.name.startswith("mpc.")
    }


def test_every_registry_controller_says_what_it_reads():
    assert set(CONTROLLER_SETTINGS) == set(CONTROLLERS)


@pytest.mark.parametrize("controller", NO_MPC)
def test_mpc_settings_on_a_controller_without_them_are_refused_naming_the_parameter(controller):
    with pytest.raises(ParameterRejected) as error:
        apply_changes(_config(controller), {"mpc.q_velocity": 1.0})
    assert str(error.value) == f"parameter 'mpc.q_velocity': controller '{controller}' has no MPC settings"
    assert error.value.name == "mpc.q_velocity"


@pytest.mark.parametrize("controller", ["mpc-oracle", "nmpc-nominal", "geometric"])
def test_a_model_path_on_a_controller_without_a_learned_model_is_refused(controller):
    with pytest.raises(
        ParameterRejected, match=f"^parameter 'model_path': controller '{controller}' has no learned model$"
    ):
        apply_changes(_config(controller), {"model_path": "/some/model"})


@pytest.mark.parametrize("controller", ["nnmpc", "mpc-oracle"])
def test_mpc_settings_take_effect_on_the_cascade_mpcs(controller):
    old = _config(controller)
    new = apply_changes(old, {"mpc.q_velocity": 1.0, "mpc.q_position": [1.0, 2.0, 3.0]})
    assert new.mpc == replace(old.mpc, q_velocity=1.0, q_position=(1.0, 2.0, 3.0)) and needs_rebuild(old, new)


def test_model_path_takes_effect_where_a_learned_model_is_flown():
    for controller in ("nnmpc", "nmpc-node"):
        old = _config(controller)
        new = apply_changes(old, {"model_path": "/some/model"})
        assert new.model_path == "/some/model" and new.options.model == "/some/model" and needs_rebuild(old, new)


@pytest.mark.parametrize(
    "changes,failing",
    [
        ({"mpc.q_velocity": 1.0, "mpc.linearisation": "exact"}, "mpc.linearisation"),
        ({"mpc.linearisation": "ltv", "mpc.q_velocity": 1.0, "mpc.du_max": float("nan")}, "mpc.du_max"),
        ({"mpc.q_velocity": 1.0, "mpc.horizon": 10}, "mpc.horizon"),  # the attitude horizon (20) no longer fits
        ({"mpc.q_velocity": 1.0, "mpc.control_horizon": 30}, "mpc.control_horizon"),
        ({"mpc.r_input": 0.5, "mpc.q_position": [1.0, 2.0]}, "mpc.q_position"),
    ],
)
def test_a_failing_batch_names_the_parameter_that_failed(changes, failing):
    with pytest.raises(ParameterRejected) as error:
        apply_changes(_config("nnmpc"), changes)
    assert error.value.name == failing and str(error.value).startswith(f"parameter '{failing}': MPC parameter ")


def test_a_batch_that_changes_both_horizons_at_once_is_accepted():
    new = apply_changes(_config("nnmpc"), {"mpc.horizon": 15, "mpc.attitude_horizon": 15})
    assert (new.mpc.horizon, new.mpc.attitude_horizon, new.reference_points) == (15, 15, 16)


def test_mpc_config_errors_carry_the_field_names():
    with pytest.raises(MPCConfigError) as error:
        MPCConfig(horizon=10)
    assert (error.value.name, error.value.value, error.value.fields) == (
        "attitude_horizon",
        20,
        ("attitude_horizon", "horizon"),
    )
    assert isinstance(error.value, NnmpcError) and isinstance(error.value, ValueError)
    with pytest.raises(MPCConfigError) as error:
        MPCConfig(control_horizon=30)
    assert error.value.fields == ("control_horizon", "horizon", "attitude_horizon")
    with pytest.raises(MPCConfigError) as error:
        MPCConfig(linearisation="exact")
    assert (
        str(error.value) == "MPC parameter 'linearisation' = 'exact': one of current, ltv, rti"
        and error.value.name == "linearisation"
    )


def test_start_up_values_are_validated_once_naming_the_parameter():
    with pytest.raises(ParameterRejected) as error:
        config_from_values({"controller": "nope"})
    assert str(error.value) == f"parameter 'controller' = 'nope': unknown; known: {', '.join(CONTROLLERS)}"
    with pytest.raises(ParameterRejected) as error:
        config_from_values({"mpc.horizon": 10})  # the attitude horizon is left at its default: the horizon was given
    assert error.value.name == "mpc.horizon"
    with pytest.raises(ParameterRejected) as error:
        config_from_values({"m": 20.0})  # hover would need u > u_max
    assert error.value.name == "m"
    with pytest.raises(ParameterRejected, match=r"^parameter 'recover_ticks' = 0: must lie in"):
        ControllerNodeConfig(recover_ticks=0)
    assert config_from_values({"dt": 0.05}).mpc.dt == 0.05  # the MPC ticks with the node


def test_watchdog_settings_change_and_rclpy_s_own_parameters_are_left_alone():
    old = _config("geometric")
    new = apply_changes(old, {"odom_timeout_s": 0.5, "recover_ticks": 5, "use_sim_time": True})
    assert (new.odom_timeout_s, new.recover_ticks) == (0.5, 5) and not needs_rebuild(old, new)
    with pytest.raises(ParameterRejected, match=r"^parameter 'dt': is read-only"):
        apply_changes(old, {"dt": 0.2})


def test_help_lists_every_parameter_with_its_default():
    text = help_text()
    assert text.startswith("usage: node [-h]")
    for spec in NODE_PARAMETERS:
        assert f"  {spec.name} = {parameter_defaults()[spec.name]!r}" in text and spec.description in text
    assert help_requested(["--help"]) and help_requested(["-h", "--ros-args"]) and not help_requested([])
    assert not help_requested(["--ros-args", "-p", "x:=1", "-h"])  # after --ros-args: ROS's arguments


def test_setting_the_same_model_path_again_rebuilds_the_controller():
    """A model retrained in place is reloaded by setting model_path to its folder again."""
    old = _config("nnmpc")
    controller = build_controller(old)
    new, rebuilt = reconfigure(old, controller, {"model_path": old.model_path or ""})
    assert new == old and rebuilt is not controller
    same, kept = reconfigure(old, controller, {"odom_timeout_s": old.odom_timeout_s})
    assert same == old and kept is controller  # a watchdog setting never rebuilds


@pytest.mark.parametrize(
    "controller, name, value, what",
    [
        ("geometric", "mpc.horizon", 30, "MPC settings"),
        ("nmpc-nominal", "mpc.q_velocity", 1.0, "MPC settings"),
        ("mpc-oracle", "model_path", "/some/model", "learned model"),
        ("geometric", "model_path", "/some/model", "learned model"),
    ],
)
def test_a_setting_the_controller_does_not_read_is_refused_at_start_up_too(controller, name, value, what):
    with pytest.raises(ParameterRejected, match=f"^parameter '{name}': controller '{controller}' has no {what}$"):
        config_from_values({"controller": controller, name: value})


def test_defaults_of_unread_settings_are_accepted_at_start_up():
    """Every node declares every parameter: their defaults (a launcher's model_path:='') are not a request."""
    assert config_from_values({"controller": "geometric", "model_path": ""}).controller == "geometric"


def test_the_config_id_names_what_the_controller_is_built_from():
    base = config_from_values({})
    assert config_id(base) == config_id(config_from_values({})) and config_id(base).startswith("nnmpc-")
    changed = apply_changes(base, {"mpc.q_velocity": 1.0})
    assert config_id(changed) != config_id(base)
    assert config_id(apply_changes(changed, {"mpc.q_velocity": base.mpc.q_velocity})) == config_id(base)
    assert config_id(apply_changes(base, {"odom_timeout_s": 0.5})) == config_id(base)  # a watchdog: not built from
    with pytest.raises(ValueError):
        float(config_id(base))  # never a number: the bag reader makes numeric diagnostics columns


def test_first_command_waits_for_reads_topic_at_node_entries_and_refuses_others_by_name():
    config = config_from_values({"first_command_waits_for": ["", "/quad/rotor_cmd@recorder"]})
    assert config.first_command_waits_for == (("/quad/rotor_cmd", "recorder"),)
    assert config_from_values({"first_command_waits_for": [""]}).first_command_waits_for == ()
    for bad in ("/quad/rotor_cmd", "quad/rotor_cmd@recorder", "/quad/rotor_cmd@", "/a@b@c", "/a@ns/recorder"):
        with pytest.raises(ParameterRejected) as info:
            config_from_values({"first_command_waits_for": [bad]})
        assert info.value.name == "first_command_waits_for" and repr(bad) in str(info.value)
