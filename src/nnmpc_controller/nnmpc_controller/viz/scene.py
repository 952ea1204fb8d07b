"""The flight's 3D scene as ``visualization_msgs/msg/MarkerArray``, from the graph's own serialized messages.

A scene per odometry message (the recorder: at most one per ``scene_period_s``, 0.1 s), built from what the
graph already publishes and nothing else, by the same code in the live bridge
(:mod:`nnmpc_controller.nodes.viz`) and the recorder (``/nnmpc/scene`` in every bag), so that one Foxglove
layout serves both (the bridge draws only while a viewer watches: its flown path starts then):

- ``vehicle``: the body (a cube), one arm per rotor (a thin cube from the centre to the rotor) and the
  rotor discs (cylinders), in ``base_link`` with ``frame_locked``: the viewer moves them with ``/tf``;
- ``flown_path``: the positions flown, one point per :attr:`ScenePainter.history_period_s` (so the
  message stays the same size at any control rate), the last :attr:`ScenePainter.history_s` seconds;
- ``reference``: the reference horizon of the latest ``/quad/reference``;
- ``predicted``: the MPC's predicted positions of the latest ``/nnmpc/predicted_path``.

Why MarkerArray and not Foxglove's own SceneUpdate: the bags are ROS 2 MCAP (``ros2msg`` schemas, ``cdr``
messages) that rosbags and this project's readers decode; Foxglove's schemas exist as protobuf, JSON and
flatbuffer only (``foxglove_msgs`` is not on PyPI), and Foxglove's 3D panel draws MarkerArray natively.
Built as rosbags' Jazzy type-store objects; the odometry and the predicted path are read, and the scene
written, by :mod:`~nnmpc_controller.viz.scene_cdr`, byte for byte as that type store does it in a third of its
time (the recorder paints a scene every tick at 10 Hz).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

from nnmpc_controller.viz.scene_cdr import MarkerArrayCdr, odometry_pose, path_positions
from quad_common.errors import HorizonError
from quad_common.horizon_cdr import cdr_to_horizon
from quad_common.vehicle import Vehicle

__all__ = ["ODOMETRY_TOPIC", "SCENE_INPUTS", "SCENE_TOPIC", "SCENE_TYPE", "ScenePainter", "arm_pose"]

SCENE_TOPIC = "/nnmpc/scene"
SCENE_TYPE = "visualization_msgs/msg/MarkerArray"
ODOMETRY_TOPIC = "/quad/odom"  # each of its messages gives a scene (ScenePainter.on_odometry)
# The other topics a scene is drawn from, and the ScenePainter method each goes to.
SCENE_INPUTS = {"/quad/reference": "on_reference", "/nnmpc/predicted_path": "on_predicted_path"}
WORLD = "world"

_CUBE, _CYLINDER, _LINE_STRIP = 1, 3, 4  # visualization_msgs/msg/Marker types
_ADD = 0


@dataclass(frozen=True)
class _Colour:
    r: float
    g: float
    b: float
    a: float = 1.0


BODY = _Colour(0.25, 0.25, 0.3)
ARM = _Colour(0.45, 0.45, 0.5)
ROTOR_CCW = _Colour(0.2, 0.6, 1.0, 0.6)  # spin +1
ROTOR_CW = _Colour(1.0, 0.5, 0.1, 0.6)  # spin -1
FLOWN = _Colour(0.2, 0.8, 0.2)
REFERENCE = _Colour(1.0, 1.0, 1.0, 0.8)
PREDICTED = _Colour(1.0, 0.2, 0.8)


def arm_pose(x: float, y: float) -> tuple[tuple[float, float, float], tuple[float, float, float, float], float]:
    """An arm from the body centre to the rotor at (x, y): its centre, its yaw quaternion (x, y, z, w) and length."""
    yaw = math.atan2(y, x)
    return (x / 2.0, y / 2.0, 0.0), (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)), math.hypot(x, y)


class ScenePainter:
    """Keeps the latest reference and prediction and the flown history; :meth:`on_odometry` returns the scene."""

    def __init__(self, vehicle: Vehicle, *, history_s: float = 20.0, history_period_s: float = 0.1) -> None:
        from rosbags.typesys import Stores, get_typestore

        if not (history_s > 0.0 and history_period_s > 0.0):
            raise ValueError(f"history_s {history_s!r} and history_period_s {history_period_s!r} must be > 0")
        self._store = get_typestore(Stores.ROS2_JAZZY)
        self._t = self._store.types
        self.history_s = history_s
        self.history_period_s = history_period_s
        self._history: deque[Any] = deque(maxlen=max(2, round(history_s / history_period_s)))
        self._last_history_ns: int | None = None
        self._held: dict[str, bytes] = {}  # the latest message of each input topic, decoded at the next scene
        # Built once and reused: every marker shares one header per frame, whose stamp each scene sets; the
        # line markers get new point lists when their message comes, not at every tick.
        t = self._t
        self._stamp: Any = t["builtin_interfaces/msg/Time"](sec=0, nanosec=0)
        self._world: Any = t["std_msgs/msg/Header"](stamp=self._stamp, frame_id=WORLD)
        self._body: Any = t["std_msgs/msg/Header"](stamp=self._stamp, frame_id="base_link")
        self._empty_image = t["sensor_msgs/msg/CompressedImage"](
            header=t["std_msgs/msg/Header"](stamp=self._stamp, frame_id=""), format="", data=_EMPTY_BYTES
        )
        self._empty_mesh = t["visualization_msgs/msg/MeshFile"](filename="", data=_EMPTY_BYTES)
        self._vehicle = [self._marker(self._body, *shape, frame_locked=True) for shape in self._vehicle_shapes(vehicle)]
        self._flown = self._line("flown_path", FLOWN, 0.03)
        self._reference = self._line("reference", REFERENCE, 0.02)
        self._predicted = self._line("predicted", PREDICTED, 0.03)
        self._array = t[SCENE_TYPE](markers=[*self._vehicle, self._flown, self._reference, self._predicted])
        self._lines = [self._flown, self._reference, self._predicted]
        self._cdr = MarkerArrayCdr(self._vehicle)  # the vehicle's markers change only in their stamps

    def markers(self) -> Any:
        """The scene's ``visualization_msgs/msg/MarkerArray`` as rosbags objects, as the last scene drew it: its
        type-store serialization is that scene's bytes (what the tests and ``nnmpc bench`` compare with)."""
        return self._array

    # -- inputs ---------------------------------------------------------------------------------------------
    def hold(self, topic: str, data: bytes) -> None:
        """Keep the latest message of a :data:`SCENE_INPUTS` topic; :meth:`scene` decodes it (only then)."""
        self._held[topic] = data

    def scene(self, odometry: bytes) -> bytes | None:
        """The held inputs decoded, then :meth:`on_odometry`: the scene at this odometry."""
        held, self._held = self._held, {}
        for topic, data in held.items():
            getattr(self, SCENE_INPUTS[topic])(data)
        return self.on_odometry(odometry)

    def _point(self, x: Any, y: Any, z: Any) -> Any:
        return self._t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=float(z))

    def on_reference(self, data: bytes) -> None:
        """A serialized ``trajectory_msgs/msg/MultiDOFJointTrajectory``: its points' first transforms.

        A reference horizon of this stack is decoded straight from its bytes (:func:`cdr_to_horizon`: a tenth
        of the type store's time, every tick, in the recorder); any other such message, by the type store.
        """
        try:
            position = cdr_to_horizon(data).position
        except HorizonError:  # not a valid horizon (a hand-published message, say): read it as it is
            pass
        else:
            self._reference.points = [self._point(x, y, z) for x, y, z in position.tolist()]
            return
        msg: Any = self._store.deserialize_cdr(data, "trajectory_msgs/msg/MultiDOFJointTrajectory")
        self._reference.points = [
            self._point(p.transforms[0].translation.x, p.transforms[0].translation.y, p.transforms[0].translation.z)
            for p in msg.points
            if p.transforms
        ]

    def on_predicted_path(self, data: bytes) -> None:
        """A serialized ``nav_msgs/msg/Path``: its poses' positions."""
        self._predicted.points = [self._point(x, y, z) for x, y, z in path_positions(data)]

    def on_odometry(self, data: bytes) -> bytes | None:
        """A serialized ``nav_msgs/msg/Odometry``: the scene at its stamp, serialized (None: a non-finite pose,
        nothing drawn and the history kept)."""
        sec, nanosec, child_frame_id, pose = odometry_pose(data)
        if not all(math.isfinite(v) for v in pose):
            return None
        t_ns = sec * 1_000_000_000 + nanosec
        self._stamp.sec, self._stamp.nanosec = sec, nanosec
        self._body.frame_id = child_frame_id
        here = self._point(*pose[:3])
        if self._last_history_ns is not None and t_ns < self._last_history_ns:
            self._history.clear()  # time went back: a new flight
            self._last_history_ns = None
        if self._last_history_ns is None or t_ns - self._last_history_ns >= round(self.history_period_s * 1e9):
            self._history.append(here)
            self._last_history_ns = t_ns
            self._flown.points = list(self._history)
        else:  # the flown line ends where the vehicle is now, between two history points too
            self._flown.points = [*self._history, here]
        return self._cdr.cdr(sec, nanosec, self._lines, key=child_frame_id)

    # -- shapes ---------------------------------------------------------------------------------------------
    @staticmethod
    def _vehicle_shapes(vehicle: Vehicle) -> list[tuple[str, int, int, tuple[Any, ...], tuple[float, ...], _Colour]]:
        """(ns, id, type, pose (position, quaternion xyzw), size, colour) of the body, arms and rotors."""
        arms = [arm_pose(r.position[0], r.position[1]) for r in vehicle.rotors]
        span = max(length for _, _, length in arms)
        body = 0.4 * span
        shapes: list[tuple[str, int, int, tuple[Any, ...], tuple[float, ...], _Colour]] = [
            ("vehicle", 0, _CUBE, ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)), (body, body, 0.3 * body), BODY)
        ]
        for i, ((centre, quat, length), rotor) in enumerate(zip(arms, vehicle.rotors, strict=True)):
            shapes.append(("vehicle", 1 + i, _CUBE, (centre, quat), (length, 0.08 * span, 0.05 * span), ARM))
            disc = 0.8 * span * math.sin(math.pi / len(vehicle.rotors))  # neighbouring discs do not overlap
            position = (rotor.position[0], rotor.position[1], rotor.position[2] + 0.05 * span)
            colour = ROTOR_CCW if rotor.spin > 0 else ROTOR_CW
            shapes.append(
                ("vehicle", 1 + len(arms) + i, _CYLINDER, (position, (0.0, 0.0, 0.0, 1.0)), (disc, disc, 0.01), colour)
            )
        return shapes

    def _marker(
        self,
        header: Any,
        ns: str,
        marker_id: int,
        kind: int,
        pose: tuple[Any, ...],
        size: tuple[float, ...],
        colour: _Colour,
        *,
        frame_locked: bool = False,
    ) -> Any:
        t = self._t
        (px, py, pz), (qx, qy, qz, qw) = pose
        return t["visualization_msgs/msg/Marker"](
            header=header,
            ns=ns,
            id=marker_id,
            type=kind,
            action=_ADD,
            pose=t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=float(px), y=float(py), z=float(pz)),
                orientation=t["geometry_msgs/msg/Quaternion"](x=float(qx), y=float(qy), z=float(qz), w=float(qw)),
            ),
            scale=t["geometry_msgs/msg/Vector3"](x=float(size[0]), y=float(size[1]), z=float(size[2])),
            color=t["std_msgs/msg/ColorRGBA"](r=colour.r, g=colour.g, b=colour.b, a=colour.a),
            lifetime=t["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
            frame_locked=frame_locked,
            points=[],
            colors=[],
            texture_resource="",
            texture=self._empty_image,
            uv_coordinates=[],
            text="",
            mesh_resource="",
            mesh_file=self._empty_mesh,
            mesh_use_embedded_materials=False,
        )

    def _line(self, ns: str, colour: _Colour, width: float) -> Any:
        """A LINE_STRIP in ``world`` (scale.x is its width), identity pose, no points yet."""
        identity = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        return self._marker(self._world, ns, 0, _LINE_STRIP, identity, (width, 0.0, 0.0), colour)


def _empty_bytes() -> Any:
    import numpy as np

    return np.zeros(0, dtype=np.uint8)


_EMPTY_BYTES = _empty_bytes()
