"""ROS 2 parameter files for the graph: the shipped ones, and a user's file checked before anything starts.

Each package ships one YAML per node with every parameter and its default (``quad_sim/config/quad_sim.yaml``,
``traj_gen/config/traj_gen.yaml``, ``nnmpc_controller/config/{nnmpc_controller,recorder,viz}.yaml``); the tests
keep each equal to what the node declares. Parameters without a default value are shown commented out
(``# name: value``), and still count as known names here.

``nnmpc fly --params-file FILE`` reads a user's file with :func:`read_params_file`: its node names must be the
graph's (with or without the leading ``/``, or the ``/**`` wildcard for all of them) and its parameter names
ones that node declares, else :class:`~nnmpc_controller.errors.FlightSpecError` names the node or parameter
(exit status 2, nothing started). Its values become ``--param`` entries, so ``--param`` on the command line
overrides the file, and the file overrides the launcher's per-flight settings, as ``--param`` does.
"""

from __future__ import annotations

import re
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from nnmpc_controller.errors import FlightSpecError

__all__ = [
    "ROS_BUILTIN",
    "SHIPPED",
    "WILDCARD",
    "check_param_names",
    "read_params_file",
    "shipped_file",
    "shipped_names",
    "yaml_value",
]

# node name -> (package, file under that package's config/)
SHIPPED: dict[str, tuple[str, str]] = {
    "recorder": ("nnmpc_controller", "recorder.yaml"),
    "traj_gen": ("traj_gen", "traj_gen.yaml"),
    "nnmpc_controller": ("nnmpc_controller", "nnmpc_controller.yaml"),
    "quad_sim": ("quad_sim", "quad_sim.yaml"),
    "viz": ("nnmpc_controller", "viz.yaml"),
}
WILDCARD = "/**"
ROS_BUILTIN = frozenset({"use_sim_time", "start_type_description_service"})  # declared by rclpy on every node
_COMMENTED = re.compile(r"^\s*#\s*([A-Za-z_][\w.]*):\s")


def shipped_file(node: str) -> Path:
    """The shipped parameter file of ``node``."""
    package, name = SHIPPED[node]
    return Path(str(resources.files(package).joinpath("config", name)))


@cache  # read once per node, not once per parameter of a user's file
def shipped_names(node: str) -> frozenset[str]:
    """Every parameter ``node`` declares: the shipped file's keys and its commented-out ones."""
    text = shipped_file(node).read_text()
    keys = set(yaml.safe_load(text)[node]["ros__parameters"])
    in_block = False
    for line in text.splitlines():
        in_block = in_block or line.strip() == "ros__parameters:"
        if in_block and (match := _COMMENTED.match(line)):
            keys.add(match.group(1))
    return frozenset(keys)


def yaml_value(value: Any) -> str:
    """A YAML value as a ``-p name:=value`` override's text (rcl reads it as YAML again)."""
    if isinstance(value, str):
        return value
    return yaml.safe_dump(value, default_flow_style=True, width=10**6).strip().removesuffix("...").strip()


def read_params_file(path: Path) -> dict[str, dict[str, str]]:
    """``{node: {name: value text}}`` from a ROS 2 parameter file; FlightSpecError names what is wrong."""
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise FlightSpecError("--params-file", f"{path}: cannot read ({exc.strerror or exc})") from exc
    except yaml.YAMLError as exc:
        raise FlightSpecError("--params-file", f"{path}: not valid YAML ({exc})") from exc
    if not isinstance(data, dict) or not data:
        raise FlightSpecError("--params-file", f"{path}: expected 'NODE: {{ros__parameters: {{...}}}}' entries")
    out: dict[str, dict[str, str]] = {}
    for raw_node, body in data.items():
        node = str(raw_node)
        targets = list(SHIPPED) if node == WILDCARD else [node.removeprefix("/")]
        if targets[0] not in SHIPPED:
            raise FlightSpecError(
                "--params-file", f"{path}: unknown node {node!r}; nodes: {', '.join(SHIPPED)} or {WILDCARD!r}"
            )
        if (
            not isinstance(body, dict)
            or set(body) != {"ros__parameters"}
            or not isinstance(body["ros__parameters"], dict)
        ):
            raise FlightSpecError(
                "--params-file", f"{path}: node {node!r} must hold exactly 'ros__parameters: {{...}}'"
            )
        for name, value in _flatten(body["ros__parameters"]).items():
            known = [t for t in targets if name in shipped_names(t)]
            if not known:
                raise FlightSpecError("--params-file", f"{path}: node {node!r} has no parameter {name!r}")
            for target in known:
                out.setdefault(target, {})[name] = yaml_value(value)
    return out


def check_param_names(node: str, names: Any) -> None:
    """FlightSpecError naming the first of ``names`` that ``node`` does not declare (``--param NODE:NAME:=V``)."""
    import difflib

    known = shipped_names(node) | ROS_BUILTIN
    for name in names:
        if name not in known:
            close = difflib.get_close_matches(name, sorted(known), n=3, cutoff=0.6)
            hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
            raise FlightSpecError(
                "--param",
                f"--param {node}:{name}: node '{node}' has no parameter '{name}'{hint} (its parameters, with their "
                f"defaults: {shipped_file(node)})",
            )


def _flatten(params: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested YAML (``mpc: {horizon: 30}``) as ROS dotted names (``mpc.horizon``), as rcl reads a file."""
    flat: dict[str, Any] = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat
