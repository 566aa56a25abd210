"""live_view: the graph's topics, live in Foxglove (`nmpcb demo --view`), over the Foxglove WebSocket protocol.

Every discovered topic is advertised as a channel with its full message definition; a topic is
subscribed on the ROS side only while a Foxglove client subscribes to its channel, and its CDR
bytes are forwarded undecoded (the core: live_view.py). With no client watching, the node costs
one look at the graph every `discovery_period` and its diagnostics.

As the recorder, it subscribes raw on a hidden intake node that no executor spins: while any
subscription is open, a timer takes what each holds every `drain_period`, so a message costs no
executor wake-up of its own.

The server binds to `host` (127.0.0.1: this machine only). On the robot, reach it through an SSH
tunnel (docs/robot.md) rather than binding 0.0.0.0, which serves the car's topics to the network.
"""
from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from typing import Dict, Optional, Set

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from nmpcb_bag.definitions import DefinitionNotFound, message_definition
from nmpcb_bag.reader import UnknownMessageType, message_class
from nmpcb_bag.recorder_node import is_hidden, recorded_qos, request_qos, split_list
from nmpcb_bringup.live_view import (
    FOOTPRINT_TYPE,
    TF_TYPE,
    LiveView,
    Mounting,
    footprint_message,
    odometry_pose,
    tf_message,
    tf_message_definition,
)
from nmpcb_common.node import Diagnostics, declare_parameters, spin_node
from nmpcb_common.params import param
from nmpcb_common.vehicle import VehicleParams


@dataclass
class LiveViewParams:
    host: str = param('127.0.0.1', '', 'address the Foxglove WebSocket server binds to; 127.0.0.1 = this machine '
                      'only (from another one: an SSH tunnel, docs/robot.md)')
    port: int = param(8765, '', 'TCP port of the server (in Foxglove: Open connection, ws://HOST:PORT); 0 = any free')
    topics: str = param('', '', 'topics to serve, separated by spaces or commas; empty = all')
    exclude: str = param('', '', 'regular expression; matching topic names are not served')
    discovery_period: float = param(1.0, 's', 'time between looks for new topics and for what clients subscribe to')
    drain_period: float = param(0.05, 's', 'time between takes of what the subscriptions hold, while a client '
                                'watches')
    subscription_depth: int = param(10, '', "history depth of each subscription (it must hold a drain period's "
                                    'messages)')


@dataclass
class MountingParams:
    # For the transforms the view makes where the graph publishes no tf (as perception's).
    laser_frame: str = param('laser', '', 'frame_id of the scans')
    mount_x: float = param(0.0, 'm', 'laser position in base_link')
    mount_y: float = param(0.0, 'm', 'laser position in base_link')
    mount_yaw: float = param(0.0, 'rad', 'laser heading in base_link')


PARAMETERS = (('', LiveViewParams), ('', MountingParams), ('vehicle.', VehicleParams))


class LiveViewNode(Node):
    def __init__(self, **node_kwargs):
        super().__init__('live_view', **node_kwargs)
        self.params, mounting, self.vehicle = declare_parameters(self, PARAMETERS)
        p = self.params
        self.mounting = Mounting(mounting.laser_frame, mounting.mount_x, mounting.mount_y, mounting.mount_yaw)
        self.diagnostics = Diagnostics(self)
        self._topics = {self.resolve_topic_name(t) for t in split_list(p.topics)}
        self._exclude = re.compile(p.exclude) if p.exclude else None
        self._odom = self.resolve_topic_name('odom')
        self._tf = self.resolve_topic_name('tf')
        self._footprint_channel = self.resolve_topic_name('~/footprint')
        self._tf_channel = self.resolve_topic_name('~/tf')
        self.view = LiveView(p.host, p.port, name=self.get_fully_qualified_name())
        self._served: Dict[str, str] = {}          # ROS topics served -> their type
        self._ignored: Set[str] = set()
        self._forwarding: Dict[str, object] = {}
        self._drain_timer = None
        self.view.advertise(self._footprint_channel, FOOTPRINT_TYPE, message_definition(FOOTPRINT_TYPE))
        self.diagnostics.set('url', self.view.url)
        self.get_logger().info(f'live view on {self.view.url}: in Foxglove, Open connection, Foxglove WebSocket; '
                               'layout docs/foxglove/nmpcb.json')
        # Wall-clock timers, as the recorder's: with use_sim_time the node clock waits for /clock.
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._intake = rclpy.create_node(f'_{self.get_name()}_intake', namespace=self.get_namespace(),
                                         context=self.context, start_parameter_services=False,
                                         enable_rosout=False)
        self.create_timer(p.discovery_period, self.discover, clock=self._steady)
        self.discover()

    # -- what is served ---------------------------------------------------------------------
    def _wanted(self, topic: str) -> bool:
        listed = topic in self._topics if self._topics else not is_hidden(topic)
        return listed and not (self._exclude and self._exclude.search(topic))

    def discover(self) -> None:
        graph = dict(self.get_topic_names_and_types())
        for topic, types in graph.items():
            if topic not in self._served and topic not in self._ignored and self._wanted(topic):
                self._advertise(topic, types)
        for topic in [t for t in self._served if t not in graph]:
            self._unsubscribe(topic)
            self.view.unadvertise(topic)
            del self._served[topic]
        # The graph's own transforms where it has them; else the view's, made from the odometry.
        derives_tf = self._tf_channel in self.view.topics()
        if self._tf in graph and derives_tf:
            self.view.unadvertise(self._tf_channel)
        elif self._tf not in graph and not derives_tf:
            self.view.advertise(self._tf_channel, TF_TYPE, tf_message_definition())
        self._serve()
        self.diagnostics.set('channels', len(self.view.topics()))
        self.diagnostics.set('subscriptions', len(self._forwarding))

    def _advertise(self, topic: str, types) -> None:
        try:
            if len(types) != 1:
                raise ValueError(f'published with several types ({", ".join(types)})')
            message_class(types[0])
            definition = message_definition(types[0])
        except (UnknownMessageType, DefinitionNotFound, ValueError) as err:
            self._ignored.add(topic)
            self.diagnostics.count('topics_not_served')
            self.get_logger().warning(f'not serving {topic}: {err}')
            return
        self.view.advertise(topic, types[0], definition)
        self._served[topic] = types[0]

    def _derived_demand(self, watched) -> Set[str]:
        return watched & {self._footprint_channel, self._tf_channel}

    def _serve(self) -> None:
        """Subscribe to what clients watch (the odometry for the channels made from it), and to nothing else."""
        watched = self.view.demand.topics()
        needed = {t for t in watched if t in self._served}
        if self._derived_demand(watched) and self._odom in self._served:
            needed.add(self._odom)
        for topic in needed - set(self._forwarding):
            self._subscribe(topic)
        for topic in set(self._forwarding) - needed:
            self._unsubscribe(topic)
        if self._forwarding and self._drain_timer is None:
            self._drain_timer = self.create_timer(self.params.drain_period, self.drain, clock=self._steady)
        elif not self._forwarding and self._drain_timer is not None:
            self.destroy_timer(self._drain_timer)
            self._drain_timer = None

    def _subscribe(self, topic: str) -> None:
        offered = [recorded_qos(info.qos_profile) for info in self.get_publishers_info_by_topic(topic)]
        if not offered:
            return          # no publisher yet: the QoS to ask for is not known; the next look tries again
        qos = request_qos(offered, self.params.subscription_depth)
        # No executor spins the intake node, so the callback is never called: drain() takes.
        self._forwarding[topic] = self._intake.create_subscription(
            message_class(self._served[topic]), topic, lambda _: None, qos, raw=True)

    def _unsubscribe(self, topic: str) -> None:
        subscription = self._forwarding.pop(topic, None)
        if subscription is not None:
            self._intake.destroy_subscription(subscription)

    # -- forwarding -------------------------------------------------------------------------
    def drain(self) -> None:
        """Forward what every subscription holds; the footprint and transforms from the latest odometry."""
        watched = self.view.demand.topics()
        forwarded = 0
        latest_odometry: Optional[tuple] = None
        for topic, sub in self._forwarding.items():
            forward = topic in watched
            with sub.handle:
                while (taken := sub.handle.take_message(sub.msg_type, True)) is not None:
                    data, info = taken
                    if forward:
                        self.view.log(topic, data, info['received_timestamp'])
                        forwarded += 1
                    if topic == self._odom:
                        latest_odometry = (data, info['received_timestamp'])
        derived = self._derived_demand(watched)
        if latest_odometry is not None and derived:
            self._derive(*latest_odometry, derived)
        if forwarded:
            self.diagnostics.count('messages_forwarded', forwarded)

    def _derive(self, data: bytes, received_ns: int, channels: Set[str]) -> None:
        pose = self.diagnostics.decoded(odometry_pose, data, 'odom_rejected', self._odom)
        if pose is None:
            return
        if self._footprint_channel in channels:
            self.view.log(self._footprint_channel, footprint_message(pose, self.vehicle), received_ns)
        if self._tf_channel in channels:
            self.view.log(self._tf_channel, tf_message(pose, self.mounting), received_ns)

    def destroy_node(self) -> None:
        self.view.stop()
        self._intake.destroy_node()
        super().destroy_node()


def main(args=None) -> int:
    try:
        spin_node(LiveViewNode, args)
    except (OSError, ValueError, re.error) as err:
        # A port in use or a bad parameter is the user's to fix: say so, no traceback.
        print(f'live_view: {err}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
