"""What the planner and controller nodes work from: odometry, obstacles and the goal.

They are kept up to date by the nodes' subscriptions, with every unusable message counted.
Odometry (50 Hz from the sim) is not spun but taken at each step (`take_odometry`): its
callbacks cost the node more than the step's use of it.
"""
from __future__ import annotations

import math
import time
from typing import Callable, Optional, Tuple

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from nmpcb_common.cdr import decode_odometry
from nmpcb_common.marker_cdr import decode_obstacles
from nmpcb_common.msgconv import quaternion_to_yaw
from nmpcb_common.node import LATCHED_QOS, LATEST_QOS, RELIABLE_QOS, Diagnostics, Intake
from nmpcb_common.tracks_cdr import ObstacleTracks, decode_tracks


class PlanningInputs:
    """What the planner and controller nodes work from, kept up to date by their subscriptions.

    It holds the latest finite odometry state [x, y, v, theta] of base_link in odom that
    `take_odometry` took, with its receive time, the latest obstacle set (polygons, their stable
    ids and its stamp), the latest `obstacles/tracks` where subscribed, and the goal [x, y, theta].
    A message that cannot be used changes nothing and is counted on `diagnostics`
    (`odom_rejected`, `odom_malformed`, `obstacles_rejected`, `obstacles_malformed`,
    `tracks_malformed`, `goal_rejected`; a goal's reason is logged too).
    """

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
        self.obstacles_stamp: Optional[Tuple[int, int]] = None     # (sec, nanosec), the scan's
        self.obstacles_time = -math.inf                            # when the set came (this node's clock)
        self.tracks: Optional[ObstacleTracks] = None
        self.goal: Optional[np.ndarray] = None
        self._intake: Optional[Intake] = None
        self._odom = None

    def now(self) -> float:
        return self._node.get_clock().now().nanoseconds * 1e-9

    def subscribe(self, goal: bool, on_obstacles: Optional[Callable[[], None]] = None, tracks: bool = False) -> None:
        """Subscribe to odom and obstacles, to goal_pose too when `goal`, to obstacles/tracks when `tracks`.

        goal_pose is subscribed transient-local, to get a latched goal such as the sim's, and
        volatile, since a transient-local reader does not match a volatile writer such as RViz's
        goal tool. `on_obstacles` runs after each new obstacle set.
        """
        self._after_obstacles = on_obstacles
        # Taken as bytes: cdr and marker_cdr read them several times faster than rclpy builds the messages.
        self._intake = Intake(self._node)
        self._odom = self._intake.subscribe(Odometry, 'odom', RELIABLE_QOS)
        if tracks:
            # Subscribed before the obstacles: when both wait, the executor takes the tracks first.
            self._node.create_subscription(PointCloud2, 'obstacles/tracks', self.on_tracks, LATEST_QOS, raw=True)
        self._node.create_subscription(MarkerArray, 'obstacles', self.on_obstacles, LATEST_QOS, raw=True)
        if goal:
            self._node.create_subscription(PoseStamped, 'goal_pose', self.on_goal, LATCHED_QOS)
            self._node.create_subscription(PoseStamped, 'goal_pose', self.on_goal, RELIABLE_QOS)

    def take_odometry(self) -> None:
        """Take the odometry received since the last call, in the order it was received."""
        if self._odom is None:
            return
        taken = Intake.take(self._odom)
        if taken:
            # The middleware stamps receipt on the system clock; the node's clock may be sim time.
            offset = self.now() - time.time_ns() * 1e-9
            for data, info in taken:
                self.on_odom(data, info['received_timestamp'] * 1e-9 + offset)

    def on_odom(self, data: bytes, received: Optional[float] = None) -> None:
        """Take a serialized nav_msgs/Odometry received at `received` (node clock; default now).

        Damaged or non-finite ones are counted and dropped.
        """
        odom = self._diag.decoded(decode_odometry, data, 'odom_malformed', 'odom')
        if odom is None:
            return
        state = odom.state()
        if not np.all(np.isfinite(state)):
            self._diag.count('odom_rejected')
            return
        now = self.now() if received is None else received
        if self.state is not None and math.isfinite(self._jump_tolerance):
            moved = float(np.hypot(*(state[:2] - self.state[:2])))
            if moved > self._max_speed * max(now - self.state_time, 0.0) + self._jump_tolerance:
                self._diag.count('odom_jumps')
                self.jumped = True
        self.state, self.state_time = state, now

    def odom_age(self) -> float:
        return self.now() - self.state_time

    def obstacles_age(self) -> float:
        """Seconds since the latest obstacle set came (inf before the first)."""
        return self.now() - self.obstacles_time

    def destroy(self) -> None:
        if self._intake is not None:
            self._intake.destroy()
            self._intake = self._odom = None

    def on_obstacles(self, data: bytes) -> None:
        """Take a serialized obstacle MarkerArray; damaged bytes leave the last set in place."""
        obstacles = self._diag.decoded(decode_obstacles, data, 'obstacles_malformed', 'obstacles')
        if obstacles is None:
            return
        if obstacles.rejected:
            self._diag.count('obstacles_rejected', obstacles.rejected)
        self.ids = [i for i, _ in obstacles.polygons]
        self.obstacles_stamp, self.obstacles_time = obstacles.stamp, self.now()
        self.polygons = [poly for _, poly in obstacles.polygons]
        if self._after_obstacles is not None:
            self._after_obstacles()

    def on_tracks(self, data: bytes) -> None:
        """Take serialized obstacles/tracks; damaged bytes leave the last ones in place."""
        tracks = self._diag.decoded(decode_tracks, data, 'tracks_malformed', 'obstacles/tracks')
        if tracks is not None:
            self.tracks = tracks

    def on_goal(self, msg) -> None:
        if msg.header.frame_id and msg.header.frame_id != self.frame_id:
            self._reject_goal(f'goal_pose in frame {msg.header.frame_id!r}, expected {self.frame_id!r}')
            return
        p = msg.pose.position
        self.set_goal(np.array([p.x, p.y, quaternion_to_yaw(msg.pose.orientation)]), 'goal_pose')

    def set_goal(self, goal: np.ndarray, source: str) -> bool:
        """Return True when `goal` is new and taken; a repeated goal (a driver may repeat it) is not new."""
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
