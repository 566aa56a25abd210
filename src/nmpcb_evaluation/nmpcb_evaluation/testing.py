"""Integration-test harness: real node processes, and a probe node in the test process.

The probe node publishes, waits for topics and asserts on what arrives.

    with Graph() as graph:
        graph.start('ackermann_sim', 'nmpcb_sim.sim_node', params={'scenario': 'default'})
        odom = graph.wait_for('odom', Odometry, lambda m: m.twist.twist.linear.x > 0.5)

Each Graph holds a ROS domain of its own while it lives (`own_domain`), with loopback-only discovery.
"""
from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Dict, List, Optional

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile

from nmpcb_bringup.launcher import NodeSpec, ProcessGroup, own_domain, ros_environment
from nmpcb_common.config import config_path
from nmpcb_common.geometry import ConvexPolygon
from nmpcb_common.node import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS
from nmpcb_common.scenario import Scenario

_SENSOR_TOPICS = {'scan', 'imu/data', 'obstacles/polygons'}
_LATCHED_TOPICS = {'goal_pose', 'sim/status', 'sim/ground_truth', 'tf_static'}
# mpc_controller for integration tests: a solver needing no compiler, and a deadline for a
# loaded test machine (timing is the benchmarks' job).
TEST_CONTROLLER_PARAMS = {'solver': 'ipopt', 'deadline': 0.08}


# Deadlocks for the recovery tests, in process and in the graph: the goal at (40, 0) behind a
# wall across the way, too wide to pass, its ends bent towards the car; or boxed in by four walls.
# A rock beside the straight way to the goal, as scenario YAML: the graph tests' drive.
AROUND_THE_ROCK = """
name: around_the_rock
bounds: [-10, -20, 50, 20]
start: [0.0, 0.0, 0.0]
goal: [36.0, 0.0, 0.0]
goal_tolerance: 1.0
time_limit: 50.0
obstacles:
  - {type: circle, center: [18.0, 0.3], radius: 2.5}
"""
# A walker on the way walking at the car, head-on: the car must pass beside it (or yield), and not
# stop in its way, where it would be struck. In process and in the graph.
HEAD_ON_WALKER = """
name: head_on_walker
bounds: [-10, -20, 60, 20]
start: [0.0, 0.0, 0.0]
goal: [40.0, 0.0, 0.0]
goal_tolerance: 1.0
time_limit: 50.0
moving_obstacles:
  - {type: circle, center: [30.0, 0.0], radius: 0.4, velocity: [-1.2, 0.0]}
"""
DEADLOCK_GOAL = np.array([40.0, 0.0, 0.0])
_WALL = ConvexPolygon.rectangle(20.0, 0.0, 1.0, 16.0)
BENT_WALL = [_WALL, ConvexPolygon.rectangle(17.0, 7.5, 6.0, 1.0), ConvexPolygon.rectangle(17.0, -7.5, 6.0, 1.0)]
BOX = [ConvexPolygon.rectangle(40.0, 7.0, 14.0, 1.0), ConvexPolygon.rectangle(40.0, -7.0, 14.0, 1.0),
       ConvexPolygon.rectangle(33.0, 0.0, 1.0, 15.0), ConvexPolygon.rectangle(47.0, 0.0, 1.0, 15.0)]


def deadlock_scenario(obstacles, name: str) -> Scenario:
    """Return a scenario from (0, 0) heading +x to DEADLOCK_GOAL among `obstacles`.

    The world leaves room beyond the box (to x = 70 m, y = ±30 m): a car that goes round it
    looking for a way in stays in the world.
    """
    return Scenario(name=name, start=np.array([0.0, 0.0, 0.0]), goal=DEADLOCK_GOAL, obstacles=obstacles,
                    bounds=np.array([-10.0, -30.0, 70.0, 30.0]), time_limit=90.0)


def default_qos(topic: str) -> QoSProfile:
    """Return the QoS the topic contract gives each topic.

    Latched topics deliver their last message to a late subscriber.
    """
    if topic in _SENSOR_TOPICS:
        return SENSOR_QOS
    return LATCHED_QOS if topic in _LATCHED_TOPICS else RELIABLE_QOS


class Graph:
    def __init__(self, config: Optional[str] = 'sim_paper', log_dir: Optional[Path] = None):
        self._domain = contextlib.ExitStack()
        self.domain_id = self._domain.enter_context(own_domain())
        self.params_file = config_path(config) if config else None
        self.env = ros_environment(domain_id=self.domain_id)
        self.env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.group = ProcessGroup(self.env, output=sys.stderr, log_dir=log_dir)
        self._subscriptions: Dict[tuple, object] = {}
        self._inbox: Dict[tuple, List] = {}
        self._cond = threading.Condition()

    def __enter__(self) -> 'Graph':
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.node = rclpy.create_node('test_probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._spinner = threading.Thread(target=self._spin, daemon=True)
        self._spinner.start()
        return self

    def _spin(self) -> None:
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:
                if self.context.ok():
                    raise

    def __exit__(self, *exc) -> None:
        self.stop()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._spinner.join(timeout=2.0)
        self._domain.close()

    def start(self, name: str, module: str, params: Optional[dict] = None,
              remaps: Optional[dict] = None, params_file: Optional[Path] = None, profile: Optional[Path] = None):
        """Start a node; `profile` is a parameter file laid over the config (a simulator profile)."""
        spec = NodeSpec(name, module, params_file or self.params_file, dict(params or {}), dict(remaps or {}),
                        profile=profile)
        return self.group.start(spec)

    def stop(self) -> Dict[str, int]:
        return self.group.stop()

    def kill(self, name: str, sig: int) -> None:
        self.group.signal(name, sig)

    def publisher(self, topic: str, msg_type, qos: Optional[QoSProfile] = None):
        return self.node.create_publisher(msg_type, topic, qos or default_qos(topic))

    def subscribe(self, topic: str, msg_type, qos: Optional[QoSProfile] = None) -> List:
        """Start collecting messages on a topic; returns the live list of (receive_time, msg)."""
        key = (topic, msg_type)
        if key not in self._subscriptions:
            self._inbox[key] = []

            def collect(msg, inbox=self._inbox[key]):
                with self._cond:
                    inbox.append((time.monotonic(), msg))
                    self._cond.notify_all()
            self._subscriptions[key] = self.node.create_subscription(
                msg_type, topic, collect, qos or default_qos(topic))
        return self._inbox[key]

    def wait_for(self, topic: str, msg_type, predicate: Callable = lambda m: True,
                 timeout: float = 10.0, qos: Optional[QoSProfile] = None,
                 since: Optional[float] = None):
        """Return the first message matching predicate received after `since`.

        `since` is a time.monotonic() value; default: now, so earlier messages never match by
        accident. Fails with AssertionError on timeout or if a node process died.
        """
        since = time.monotonic() if since is None else since
        inbox = self.subscribe(topic, msg_type, qos)
        deadline = time.monotonic() + timeout
        checked = 0
        with self._cond:
            while True:
                for received, msg in inbox[checked:]:
                    if received >= since and predicate(msg):
                        return msg
                checked = len(inbox)
                dead = self.group.dead()
                if dead:
                    raise AssertionError(f'node process(es) died while waiting for {topic}: {dead}')
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise AssertionError(f'no matching message on {topic!r} within {timeout} s '
                                         f'({len(inbox)} received)')
                self._cond.wait(min(remaining, 0.2))

    def messages(self, topic: str, msg_type) -> List:
        with self._cond:
            return [m for _, m in self._inbox.get((topic, msg_type), [])]

    def call(self, service: str, srv_type, request, timeout: float = 10.0):
        """Call a service of the graph and return its response; AssertionError on timeout."""
        client = self.node.create_client(srv_type, service)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise AssertionError(f'service {service!r} not available within {timeout} s')
            future = client.call_async(request)
            deadline = time.monotonic() + timeout
            while not future.done():
                if time.monotonic() > deadline:
                    raise AssertionError(f'no response from {service!r} within {timeout} s')
                time.sleep(0.01)
            return future.result()
        finally:
            self.node.destroy_client(client)
