"""The live view's core: the graph's topics served to Foxglove over its WebSocket protocol.

Each ROS topic becomes a channel with the ROS 2 encoding (messages `cdr`, schemas `ros2msg`, the
full definition rosbag2 stores in a bag), so Foxglove reads the live graph as it reads a
recorded bag, with the same layout (docs/foxglove/nmpcb.json). The serialized messages go to
the server as they came off the wire: nothing here decodes a forwarded message.

The server is foxglove-sdk's (Rust: it frames and sends outside the GIL). It negotiates the
`foxglove.sdk.v1` subprotocol, the Foxglove WebSocket protocol of `foxglove.websocket.v1` under
the name Foxglove's current app and foxglove_bridge 3 use.

Two channels are made here from the odometry, since the graph publishes neither: the car's
footprint (geometry_msgs/PolygonStamped, the car's true rectangle at each odometry pose) and,
where no `tf` is published (the PyPI wheels have no tf2_msgs), the transforms the 3D view needs
to place the scan (tf2_msgs/TFMessage: odom -> base_link from the odometry, base_link -> laser
from the mounting).

No rclpy here.
"""
from __future__ import annotations

import math
import threading
from collections import Counter
from dataclasses import dataclass
from typing import Dict, FrozenSet, Tuple

import foxglove
import numpy as np

from nmpcb_bag.definitions import SEPARATOR, message_definition
from nmpcb_common.cdr import Reader, Writer, quaternion_yaw
from nmpcb_common.vehicle import VehicleParams

MESSAGE_ENCODING = 'cdr'
SCHEMA_ENCODING = 'ros2msg'
FOOTPRINT_TYPE = 'geometry_msgs/msg/PolygonStamped'
TF_TYPE = 'tf2_msgs/msg/TFMessage'
# tf2_msgs/msg/TFMessage.msg: written out here, since the PyPI wheels do not install tf2_msgs.
_TF_MESSAGE_TEXT = 'geometry_msgs/TransformStamped[] transforms\n'


def tf_message_definition() -> str:
    """Return the `ros2msg` definition of tf2_msgs/msg/TFMessage, as rosbag2 would store it."""
    return (_TF_MESSAGE_TEXT + f'\n{SEPARATOR}\nMSG: geometry_msgs/TransformStamped\n'
            + message_definition('geometry_msgs/msg/TransformStamped'))


class Demand:
    """Which channels Foxglove clients subscribe to: the server's listener.

    The server calls it from its own threads; the node reads `topics()` from its executor.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._subscribers: Counter = Counter()

    def on_subscribe(self, client, channel) -> None:
        with self._lock:
            self._subscribers[channel.topic] += 1

    def on_unsubscribe(self, client, channel) -> None:
        with self._lock:
            self._subscribers[channel.topic] -= 1
            if self._subscribers[channel.topic] <= 0:
                del self._subscribers[channel.topic]

    def topics(self) -> FrozenSet[str]:
        with self._lock:
            return frozenset(self._subscribers)


class LiveView:
    """A Foxglove WebSocket server and its channels, one per topic.

    OSError when the port cannot be bound (in use, or a host this machine does not have).
    """

    def __init__(self, host: str, port: int, name: str):
        self.demand = Demand()
        # A context of its own: these channels go to this server only.
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(name=name, host=host, port=port, context=self._context,
                                                 server_listener=self.demand,
                                                 supported_encodings=[MESSAGE_ENCODING])
        except RuntimeError as err:
            raise OSError(f'cannot serve the live view on {host}:{port}: {err}') from None
        self.host = host
        self.port = self._server.port
        self._channels: Dict[str, foxglove.Channel] = {}

    @property
    def url(self) -> str:
        return f'ws://{self.host}:{self.port}'

    def topics(self) -> FrozenSet[str]:
        return frozenset(self._channels)

    def advertise(self, topic: str, type_name: str, definition: str) -> None:
        schema = foxglove.Schema(name=type_name, encoding=SCHEMA_ENCODING, data=definition.encode())
        self._channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding=MESSAGE_ENCODING,
                                                 context=self._context)

    def unadvertise(self, topic: str) -> None:
        self._channels.pop(topic).close()

    def log(self, topic: str, data: bytes, time_ns: int) -> None:
        self._channels[topic].log(data, log_time=time_ns)

    def stop(self) -> None:
        self._server.stop()


@dataclass(frozen=True)
class Pose:
    """What the derived channels take from a serialized nav_msgs/Odometry."""

    sec: int
    nanosec: int
    frame_id: str
    child_frame_id: str
    x: float
    y: float
    z: float
    orientation: Tuple[float, float, float, float]     # quaternion x, y, z, w

    @property
    def yaw(self) -> float:
        return float(quaternion_yaw(*self.orientation))


def odometry_pose(data: bytes) -> Pose:
    """Return the stamp, frames and planar pose of a serialized nav_msgs/Odometry; MalformedMessage if none."""
    r = Reader(data)
    sec, nanosec = r.stamp()
    frame_id, child_frame_id = r.string(), r.string()
    x, y, z, *orientation = r.doubles(7).tolist()
    return Pose(sec, nanosec, frame_id, child_frame_id, x, y, z, tuple(orientation))


def footprint_message(pose: Pose, vehicle: VehicleParams) -> bytes:
    """Return a serialized geometry_msgs/PolygonStamped: the car's true rectangle at the pose, in its frame."""
    corners = vehicle.footprint(pose.x, pose.y, pose.yaw).vertices
    points = np.zeros((len(corners), 3), dtype='<f4')
    points[:, :2] = corners
    out = Writer()
    out.header(pose.sec, pose.nanosec, pose.frame_id)
    out.pack('I', len(points), alignment=4)
    out.array(points, alignment=4)
    return bytes(out.buf)


@dataclass(frozen=True)
class Mounting:
    """Where the LiDAR sits on the car: its frame, its pose in base_link."""

    frame_id: str
    x: float
    y: float
    yaw: float


def _transform(out: Writer, pose: Pose, parent: str, child: str, translation: Tuple[float, float, float],
               rotation: Tuple[float, float, float, float]) -> None:
    out.header(pose.sec, pose.nanosec, parent)
    out.string(child)
    out.pack('7d', *translation, *rotation, alignment=8)


def tf_message(pose: Pose, mounting: Mounting) -> bytes:
    """Return a serialized tf2_msgs/TFMessage: odom -> base_link at the pose, base_link -> laser by the mounting."""
    out = Writer()
    out.pack('I', 2, alignment=4)
    _transform(out, pose, pose.frame_id, pose.child_frame_id, (pose.x, pose.y, pose.z), pose.orientation)
    _transform(out, pose, pose.child_frame_id, mounting.frame_id, (mounting.x, mounting.y, 0.0),
               (0.0, 0.0, math.sin(mounting.yaw / 2), math.cos(mounting.yaw / 2)))
    return bytes(out.buf)
