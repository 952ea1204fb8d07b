"""The composed process's command line (:func:`nnmpc_controller.nodes.composed.parse_nodes`), and the
launcher's command for it: every node gets the arguments its own process would have had."""

from __future__ import annotations

import pytest

from nnmpc_controller.nodes.composed import COMPOSABLE, parse_nodes
from nnmpc_controller.tools import launcher
from quad_common.errors import ConfigError


def test_each_node_gets_the_arguments_up_to_the_next_node() -> None:
    argv = ["--node", "recorder", "--ros-args", "-p", "bag_path:=b.mcap", "--node", "quad_sim", "--ros-args"]
    assert parse_nodes(argv) == [("recorder", ["--ros-args", "-p", "bag_path:=b.mcap"]), ("quad_sim", ["--ros-args"])]


@pytest.mark.parametrize(
    "argv, words",
    [
        ([], "no --node quad_sim"),
        (["--node", "recorder"], "no --node quad_sim"),
        (["-p", "x:=1", "--node", "quad_sim"], "expected --node NAME, got '-p'"),
        (["--node", "viz"], "--node viz: unknown node; composable: recorder, traj_gen, nnmpc_controller, quad_sim"),
        (["--node"], "--node (none): unknown node"),
        (["--node", "quad_sim", "--node", "quad_sim"], "--node quad_sim: given twice"),
    ],
)
def test_a_bad_command_line_is_refused_by_name(argv: list[str], words: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_nodes(argv)
    assert words in str(info.value)


def test_the_launchers_composed_command_is_each_nodes_own_command(monkeypatch: pytest.MonkeyPatch) -> None:
    started = []
    monkeypatch.setattr(launcher, "find_executable", lambda package, name: f"/lib/{package}/{name}")
    monkeypatch.setattr(launcher.subprocess, "Popen", lambda args, **kwargs: started.append(args))
    spec = launcher.FlightSpec(compose=True, controller="geometric")
    params = launcher._node_params(spec)
    assert spec.processes == (launcher.COMPOSED,)
    launcher._start_process(launcher.COMPOSED, params, None, {})  # type: ignore[arg-type]
    nodes = parse_nodes(started[0][1:])
    assert [name for name, _ in nodes] == list(launcher.NODE_ORDER) == list(COMPOSABLE)
    for name, args in nodes:
        launcher._start_process(name, params, None, {})  # type: ignore[arg-type]
        assert started[-1] == [f"/lib/{launcher.EXECUTABLES[name][0]}/{launcher.EXECUTABLES[name][1]}", *args]
