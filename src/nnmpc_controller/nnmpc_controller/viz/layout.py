"""The shipped Foxglove layout (issue 19), built with foxglove-sdk's layout builder (``foxglove.layouts``).

One layout serves the live bridge (``nnmpc fly --viz``) and the recorded bags: both carry the topics of
:data:`TOPICS` under the same names and types (``/work/notes/viz_topics.md``). Two tabs:

- **Flight**: the 3D scene (fixed frame ``world``, following ``base_link``) beside the position against the
  reference per axis and the tracking error;
- **Controller**: the rotor inputs on an axis fixed to the vehicle's input limits, the tick time and the
  fallback level, beside the controller's diagnostics.

Time axis: every plot series uses ``receiveTime``. ``/quad/rotor_cmd`` (a ``Float64MultiArray``) has no header,
so ``headerStamp`` cannot plot it, and one clock for every plot keeps them in step: in a bag the receive time
is the log time, which is simulated time in this project's bags; live it is when Foxglove got the message.

``nnmpc layout --out docs/foxglove/nnmpc.json`` writes the shipped file; a test keeps it equal to
:func:`layout_json`.
"""

from __future__ import annotations

import json
import os
import re
from typing import Any, Final

import foxglove.layouts as fl

from quad_common.vehicle import DEFAULT_VEHICLE, vehicle_params

__all__ = ["TOPICS", "build_layout", "layout_json", "layout_topics"]

TOPICS: Final[dict[str, str]] = {
    "/clock": "rosgraph_msgs/msg/Clock",
    "/quad/odom": "nav_msgs/msg/Odometry",
    "/quad/reference": "trajectory_msgs/msg/MultiDOFJointTrajectory",
    "/quad/rotor_cmd": "std_msgs/msg/Float64MultiArray",
    "/nnmpc/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/nnmpc/predicted_path": "nav_msgs/msg/Path",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/nnmpc/scene": "visualization_msgs/msg/MarkerArray",
}

FIXED_FRAME: Final[str] = "world"
BODY_FRAME: Final[str] = "base_link"

# What u_i is on /quad/rotor_cmd, by QuadParams.input_quantity (the commanded quantity: an ``omega`` vehicle
# is commanded in rotor thrust, see Vehicle.commanded). ASCII, so the JSON reads the same in any terminal.
_INPUT_UNITS: Final[dict[str, str]] = {"omega_squared": "u = omega^2 [(rad/s)^2]", "thrust": "rotor thrust [N]"}
_TIME: Final = "receiveTime"  # the module docstring says why
_TOPIC_END = re.compile(r"[.{\[]")  # a message path's topic ends at its first '.', '{' or '['


def _series(value: str, label: str, **style: Any) -> fl.PlotSeries:
    return fl.PlotSeries(value=value, label=label, timestamp_method=_TIME, **style)


def _diagnostic(key: str) -> str:
    """The message path of one diagnostic value (a numeric string, which the Plot panel reads as a number)."""
    return f'/nnmpc/diagnostics.status[0].values[:]{{key=="{key}"}}.value'


def _plot(title: str, y_label: str, series: list[fl.PlotSeries], **config: Any) -> fl.PlotPanel:
    return fl.PlotPanel(
        title=title,
        config=fl.PlotConfig(
            paths=series,
            x_axis_val="timestamp",
            is_synced=True,
            show_legend=True,
            legend_display="floating",
            y_axis_label=y_label,
            **config,
        ),
    )


def _scene() -> fl.ThreeDeePanel:
    visible = fl.BaseRendererRosMarkerTopicSettings(visible=True)
    return fl.ThreeDeePanel(
        title="Scene",
        config=fl.ThreeDeeConfig(
            fixed_frame=FIXED_FRAME,
            follow_tf=BODY_FRAME,
            follow_mode="follow-position",
            topics={
                # The SDK has no settings class of its own for a transform topic; a settings object with only
                # ``visible`` set writes {"visible": true} whichever class carries it.
                "/tf": visible,
                "/nnmpc/scene": visible,
                "/nnmpc/predicted_path": fl.BaseRendererPosesTopicSettings(visible=True, type="line", line_width=0.03),
            },
            layers={"grid": fl.BaseRendererGridLayerSettings(instance_id="grid", frame_id=FIXED_FRAME, size=20)},
        ),
    )


def _position(axis: str) -> fl.PlotPanel:
    return _plot(
        f"{axis}: position and reference",
        f"{axis} [m]",
        [
            _series(f"/quad/odom.pose.pose.position.{axis}", axis),
            _series(
                f"/quad/reference.points[0].transforms[0].translation.{axis}", f"{axis} reference", line_style="dashed"
            ),
        ],
    )


def _rotor_inputs(vehicle: str | os.PathLike[str]) -> fl.PlotPanel:
    params = vehicle_params(vehicle)
    unit = _INPUT_UNITS[params.input_quantity]
    return _plot(
        f"Rotor inputs u1..u4, limits [{params.u_min:g}, {params.u_max:g}] ({unit}, {params.vehicle})",
        unit,
        [_series(f"/quad/rotor_cmd.data[{i}]", f"u{i + 1}", line_interpolation="step") for i in range(4)],
        min_y_value=params.u_min,
        max_y_value=params.u_max,
    )


def _column(*panels: fl.BasePanel, proportions: tuple[float, ...] = ()) -> fl.SplitContainer:
    sizes = proportions or (1,) * len(panels)
    return fl.SplitContainer(
        direction="column", items=[fl.SplitItem(proportion=p, content=c) for p, c in zip(sizes, panels)]
    )


def build_layout(vehicle: str | os.PathLike[str] = DEFAULT_VEHICLE) -> fl.Layout:
    """The layout for ``vehicle`` (a shipped name or a vehicle file): its input limits bound the rotor plot.

    Raises:
        VehicleError: the vehicle cannot be loaded or flown.
    """
    flight = fl.SplitContainer(
        direction="row",
        items=[
            fl.SplitItem(proportion=3, content=_scene()),
            fl.SplitItem(
                proportion=2,
                content=_column(
                    *(_position(axis) for axis in "xyz"),
                    _plot(
                        "Tracking error",
                        "|x_ref - x| [m]",
                        [_series(_diagnostic("tracking_error_m"), "tracking error")],
                        min_y_value=0.0,
                    ),
                ),
            ),
        ],
    )
    controller = fl.SplitContainer(
        direction="row",
        items=[
            fl.SplitItem(
                proportion=2,
                content=_column(
                    _rotor_inputs(vehicle),
                    _plot("Tick time", "compute [ms]", [_series(_diagnostic("compute_ms"), "compute_ms")]),
                    _plot(
                        "Fallback level",
                        "level (0 = none)",
                        [_series(_diagnostic("fallback_level"), "fallback_level", line_interpolation="step")],
                        min_y_value=0.0,
                    ),
                    proportions=(2, 1, 1),
                ),
            ),
            fl.SplitItem(
                proportion=1,
                content=fl.DiagnosticsDetailPanel(
                    title="Controller diagnostics",
                    config=fl.DiagnosticsDetailConfig(topic_to_render="/nnmpc/diagnostics"),
                ),
            ),
        ],
    )
    return fl.Layout(
        content=fl.TabContainer(
            tabs=[fl.TabItem(title="Flight", content=flight), fl.TabItem(title="Controller", content=controller)]
        )
    )


def layout_json(vehicle: str | os.PathLike[str] = DEFAULT_VEHICLE) -> str:
    """:func:`build_layout` as pretty JSON (indent 2, the builder's key order, a final newline): deterministic."""
    return json.dumps(json.loads(build_layout(vehicle).to_json()), indent=2, sort_keys=False) + "\n"


def layout_topics(doc: dict[str, Any]) -> set[str]:
    """Every topic a layout document names: each string or key that starts with '/', up to its message path."""
    found: set[str] = set()

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                walk(key)
                walk(value)
        elif isinstance(node, list):
            for item in node:
                walk(item)
        elif isinstance(node, str) and node.startswith("/"):
            found.add(_TOPIC_END.split(node, maxsplit=1)[0])

    walk(doc)
    return found
