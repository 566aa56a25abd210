"""What every nmpcb node shares: parameters declared from dataclasses, the QoS of the topic
contract, diagnostics with counters, and the body of a clean `main()`.

Node modules import this; the pure cores never do."""
from __future__ import annotations

import dataclasses
import gc
import math
import signal
import threading
from typing import Any, Callable, Dict, Optional, Type, TypeVar

import numpy as np

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from visualization_msgs.msg import MarkerArray

from nmpcb_sim.msgconv import markers_to_polygons, odometry_state, quaternion_to_yaw
from nmpcb_sim.vehicle import VehicleParams

T = TypeVar('T')
_STOP_POLL_S = 0.1

SENSOR_QOS = qos_profile_sensor_data
RELIABLE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST)
LATEST_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _ros_value(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    return value


def declare_dataclass(node: Node, cls: Type[T], prefix: str = '',
                      descriptions: Dict[str, str] | None = None) -> T:
    """Declare one ROS parameter per dataclass field (`prefix.field`, default = the field's
    default) and return the dataclass filled with the values the node was given."""
    values = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        name = f'{prefix}.{f.name}' if prefix else f.name
        if dataclasses.is_dataclass(default):
            values[f.name] = declare_dataclass(node, type(default), name, descriptions)
            continue
        desc = (descriptions or {}).get(name, f.metadata.get('doc', ''))
        value = node.declare_parameter(name, _ros_value(default),
                                       ParameterDescriptor(description=desc)).value
        if isinstance(default, float) and isinstance(value, int):
            value = float(value)
        if isinstance(default, tuple):
            value = tuple(value)
        values[f.name] = value
    return cls(**values)


def declare_vehicle(node: Node) -> VehicleParams:
    return declare_dataclass(node, VehicleParams, 'vehicle')


SHARED_PREFIXES = ('vehicle.',)


def report_unknown_parameters(node: Node) -> list:
    """Warn about parameters the node was given but never declared (typos in the YAML).
    The graph-wide `/**` block (vehicle.*) reaches every node; a node that models no car
    ignores it, a node that does reports typos in it too."""
    declared = set(node._parameters)
    given = set(getattr(node, '_parameter_overrides', {}))

    def shared_and_unused(name: str) -> bool:
        return any(name.startswith(prefix) and not any(d.startswith(prefix) for d in declared)
                   for prefix in SHARED_PREFIXES)
    unknown = sorted(p for p in given - declared if p != 'use_sim_time' and not shared_and_unused(p))
    for name in unknown:
        node.get_logger().warning(f'unknown parameter {name!r} given to {node.get_name()}; ignored')
    return unknown


class Diagnostics:
    """A node's counters and gauges, published as one DiagnosticStatus on `diagnostics`."""

    def __init__(self, node: Node, period: float = 1.0):
        self._node = node
        self._pub = node.create_publisher(DiagnosticArray, 'diagnostics', RELIABLE_QOS)
        self.counters: Dict[str, int] = {}
        self.values: Dict[str, Any] = {}
        self.level = DiagnosticStatus.OK
        self.message = 'ok'
        node.create_timer(period, self.publish)

    def count(self, key: str, n: int = 1) -> None:
        self.counters[key] = self.counters.get(key, 0) + n

    def set(self, key: str, value: Any) -> None:
        self.values[key] = value

    def status(self, level: int, message: str) -> None:
        self.level, self.message = level, message

    def publish(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        status = DiagnosticStatus(level=self.level,
                                  name=self._node.get_fully_qualified_name(), message=self.message,
                                  hardware_id=self._node.get_name())
        items = {**self.values, **self.counters}
        status.values = [KeyValue(key=k, value=_format(v)) for k, v in items.items()]
        msg.status = [status]
        self._pub.publish(msg)


class PlanningInputs:
    """What the planner and controller nodes work from, kept up to date by their subscriptions:
    the latest finite odometry state [x, y, v, theta] of base_link in odom with its receive
    time, the latest obstacle set (polygons and their stable ids), and the goal [x, y, theta].
    A message that cannot be used changes nothing and is counted on `diagnostics`
    (`odom_rejected`, `obstacles_rejected`, `goal_rejected`; a goal's reason is logged too)."""

    def __init__(self, node: Node, diagnostics: Diagnostics, frame_id: str, max_speed: float = math.inf,
                 jump_tolerance: float = math.inf):
        self._node, self._diag, self.frame_id = node, diagnostics, frame_id
        # A move between two odometry messages beyond what the car can drive (+ tolerance) is
        # a jump (an odometry reset, a sim that loads a new scenario): counted, and `jumped`
        # set for the node to start afresh.
        self._max_speed, self._jump_tolerance = max_speed, jump_tolerance
        self.jumped = False
        self._after_obstacles: Optional[Callable[[], None]] = None
        self.state: Optional[np.ndarray] = None
        self.state_time = -math.inf
        self.polygons: list = []
        self.ids: list = []
        self.goal: Optional[np.ndarray] = None

    def now(self) -> float:
        return self._node.get_clock().now().nanoseconds * 1e-9

    def subscribe(self, goal: bool, on_obstacles: Optional[Callable[[], None]] = None) -> None:
        """odom and obstacles; goal_pose too when `goal` (transient-local, to get a latched goal
        such as the sim's, and volatile, since a transient-local reader does not match a volatile
        writer such as RViz's goal tool). `on_obstacles` runs after each new obstacle set."""
        self._after_obstacles = on_obstacles
        self._node.create_subscription(Odometry, 'odom', self.on_odom, RELIABLE_QOS)
        self._node.create_subscription(MarkerArray, 'obstacles', self.on_obstacles, LATEST_QOS)
        if goal:
            self._node.create_subscription(PoseStamped, 'goal_pose', self.on_goal, LATCHED_QOS)
            self._node.create_subscription(PoseStamped, 'goal_pose', self.on_goal, RELIABLE_QOS)

    def on_odom(self, msg) -> None:
        state = odometry_state(msg)
        if not np.all(np.isfinite(state)):
            self._diag.count('odom_rejected')
            return
        now = self.now()
        if self.state is not None and math.isfinite(self._jump_tolerance):
            moved = float(np.hypot(*(state[:2] - self.state[:2])))
            if moved > self._max_speed * max(now - self.state_time, 0.0) + self._jump_tolerance:
                self._diag.count('odom_jumps')
                self.jumped = True
        self.state, self.state_time = state, now

    def odom_age(self) -> float:
        return self.now() - self.state_time

    def on_obstacles(self, msg) -> None:
        polygons, rejected = markers_to_polygons(msg)
        if rejected:
            self._diag.count('obstacles_rejected', rejected)
        self.ids = [i for i, _ in polygons]
        self.polygons = [poly for _, poly in polygons]
        if self._after_obstacles is not None:
            self._after_obstacles()

    def on_goal(self, msg) -> None:
        if msg.header.frame_id and msg.header.frame_id != self.frame_id:
            self._reject_goal(f'goal_pose in frame {msg.header.frame_id!r}, expected {self.frame_id!r}')
            return
        p = msg.pose.position
        self.set_goal(np.array([p.x, p.y, quaternion_to_yaw(msg.pose.orientation)]), 'goal_pose')

    def set_goal(self, goal: np.ndarray, source: str) -> bool:
        """True when `goal` is new and taken; a repeated goal (a driver may repeat it) is not new."""
        goal = np.asarray(goal, dtype=float).reshape(-1)
        if goal.size != 3 or not np.all(np.isfinite(goal)):
            self._reject_goal(f'{source}: a goal is [x, y, theta], finite; got {goal.tolist()}')
            return False
        if self.goal is not None and np.array_equal(goal, self.goal):
            return False
        self.goal = goal
        self._diag.set('goal', np.round(goal, 3).tolist())
        self._node.get_logger().info(f'goal from {source}: ({goal[0]:.2f}, {goal[1]:.2f}, {goal[2]:.2f})')
        return True

    def _reject_goal(self, why: str) -> None:
        self._diag.count('goal_rejected')
        self._node.get_logger().error(f'{why}; ignored')


def _format(value: Any) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


def spin_node(factory: Callable[[], Node], args=None) -> None:
    """The body of every node's main(): init, spin, clean shutdown on Ctrl-C or SIGTERM.

    SIGINT and SIGTERM only set a flag that the spin loop checks between callbacks, and the
    node is destroyed before the context shuts down: rclpy's own handlers shut the context
    down under a running callback, which then fails in take/publish like a crash."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    node = None
    try:
        node = factory()
        # What the node built at start-up (network, solver, messages' classes) lives as long as
        # the process: frozen, the collector stops walking it. A full collection otherwise takes
        # ~95 ms in the planner (180,000 objects with torch), a stall in the control chain.
        gc.collect()
        gc.freeze()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=_STOP_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
