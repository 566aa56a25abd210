"""`ackermann_sim`: stands in for the car's drivers (odom, scan, imu, cmd_vel watchdog).

`odom` is what the car's odometry measures (it drifts from the truth under the perturbations of
nmpcb_sim.perturbations); `sim/ground_truth_odom` is where the car truly is, for recording and
offline checks. The static obstacles go to `sim/ground_truth` once per scenario; the moving ones
(walkers) to `sim/ground_truth_moving` with each scan, where they are at the scan's time.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, LaserScan
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from nmpcb_common.cdr import encode_imu, encode_odometry
from nmpcb_common.marker_cdr import encode_obstacles
from nmpcb_common.msgconv import (
    scan_to_msg,
    seconds_to_stamp,
    stamp_to_seconds,
    yaw_to_quaternion,
)
from nmpcb_common.node import (
    LATCHED_QOS,
    LATEST_QOS,
    RELIABLE_QOS,
    SENSOR_QOS,
    Diagnostics,
    declare_parameters,
    spin_node,
)
from nmpcb_common.params import param
from nmpcb_common.scenario import ScenarioError
from nmpcb_common.vehicle import CommandRejected, VehicleParams
from nmpcb_sim.generators import load_scenario
from nmpcb_sim.lidar import Lidar, LidarParams
from nmpcb_sim.perturbations import PerturbationParams
from nmpcb_sim.world import CONTACT_OR_OUT, Outcome, SimParams, Simulator

try:  # tf2_msgs is part of a full ROS install, not of the PyPI wheels
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage
except ImportError:
    TFMessage = None


@dataclass(frozen=True)
class SimNodeParams:
    scenario: str = param('default', '', 'embedded scenario name or a scenario YAML path')
    seed: int = param(0, '', 'seed of the LiDAR noise, dropouts, mixed pixels and stamp jitter')
    odom_rate: float = param(50.0, 'Hz', 'odom, and the physics catching up with the wall clock')
    catch_up_step: float = param(0.1, 's', 'most physics time one odom tick advances: a simulator that was not '
                                 'scheduled for a while catches up over several ticks, taking the commands '
                                 'delivered meanwhile at the moments they were sent (keep it under the watchdog\'s '
                                 'command_timeout)')
    imu_rate: float = param(50.0, 'Hz', 'publishing of imu/data')
    publish_clock: bool = param(False, '', "publish /clock from the simulator's time")
    clock_rate: float = param(100.0, 'Hz', '/clock, when published')
    publish_ground_truth_obstacles: bool = param(False, '', "publish the scenario's obstacles on `obstacles` "
                                                 '(in place of perception)')
    ground_truth_rate: float = param(10.0, 'Hz', 'obstacles, when publish_ground_truth_obstacles')
    publish_goal: bool = param(True, '', "publish the scenario's goal on goal_pose (latched, repeated at status_rate)")
    circle_sides: int = param(16, '', 'circles are published as circumscribed polygons of this many sides')
    cmd_vel_stamped: bool = param(True, '', 'cmd_vel is TwistStamped (false: plain Twist)')
    odom_frame: str = param('odom', '', 'frame of odom, obstacles and the goal')
    base_frame: str = param('base_link', '', 'child frame of odom: the rear-axle centre')
    imu_frame: str = param('imu_link', '', 'frame_id of imu/data')
    status_rate: float = param(2.0, 'Hz', 'sim/status and diagnostics')
    gravity: float = param(9.80665, 'm/s^2', 'the IMU z acceleration')


PARAMETERS = (('', SimNodeParams), ('vehicle.', VehicleParams), ('sim.', SimParams), ('lidar.', LidarParams),
              ('perturbation.', PerturbationParams))


class AckermannSim(Node):
    def __init__(self):
        super().__init__('ackermann_sim')
        self.p, self.vehicle, sim_params, lidar_params, self.perturbation = declare_parameters(self, PARAMETERS)
        try:
            scenario = load_scenario(self.p.scenario)
        except ScenarioError as err:
            self.get_logger().fatal(str(err))
            raise SystemExit(2)
        self.sim_params = sim_params
        self.lidar = Lidar(lidar_params, np.random.default_rng(self.p.seed), self.perturbation)
        self.sim = None
        self.epoch = self._wall_now()
        self._wall_start = self.epoch
        self._last_outcome = None

        self.diag = Diagnostics(self)
        self.odom_pub = self.create_publisher(Odometry, 'odom', RELIABLE_QOS)
        self.true_odom_pub = self.create_publisher(Odometry, 'sim/ground_truth_odom', RELIABLE_QOS)
        self.scan_pub = self.create_publisher(LaserScan, 'scan', SENSOR_QOS)
        self.imu_pub = self.create_publisher(Imu, 'imu/data', SENSOR_QOS)
        self.status_pub = self.create_publisher(String, 'sim/status', LATCHED_QOS)
        cmd_type = TwistStamped if self.p.cmd_vel_stamped else Twist
        # Every command delivered is kept (not only the latest), so that a simulator that was
        # not scheduled for a while still applies each at the moment it was sent.
        self._cmd_sub = self.create_subscription(cmd_type, 'cmd_vel', self._on_cmd_vel, RELIABLE_QOS)
        self.create_timer(1.0 / self.p.odom_rate, self._on_physics)
        self.create_timer(1.0 / lidar_params.rate, self._on_scan)
        self.create_timer(1.0 / self.p.imu_rate, self._on_imu)
        self.create_timer(1.0 / self.p.status_rate, self._publish_status)
        if self.p.publish_clock:
            self.clock_pub = self.create_publisher(Clock, 'clock', 1)
            self.create_timer(1.0 / self.p.clock_rate, self._on_clock)
        # The true obstacles go to sim/ground_truth once per scenario, latched (for recording
        # and offline checks), the moving ones with each scan (they are where the scan saw
        # them); onto `obstacles` only when asked, at the rate of a perception they stand in for.
        self.ground_truth_pub = self.create_publisher(MarkerArray, 'sim/ground_truth', LATCHED_QOS)
        self.moving_truth_pub = self.create_publisher(MarkerArray, 'sim/ground_truth_moving', RELIABLE_QOS)
        self.obstacles_pub = None
        if self.p.publish_ground_truth_obstacles:
            self.obstacles_pub = self.create_publisher(MarkerArray, 'obstacles', LATEST_QOS)
            self.create_timer(1.0 / self.p.ground_truth_rate, self._publish_true_obstacles)
        self.goal_pub = self.create_publisher(PoseStamped, 'goal_pose', LATCHED_QOS) if self.p.publish_goal else None
        self.create_subscription(String, 'sim/load_scenario', self._on_load_scenario, LATEST_QOS)
        self.create_subscription(String, 'goal_status', self._on_goal_status, LATCHED_QOS)
        if TFMessage is not None:
            self._setup_tf(lidar_params)
        self._load(scenario)

    def _load(self, scenario) -> None:
        """Start (or restart) the car in a scenario; stamps stay continuous across restarts."""
        if self.sim is not None:
            self.epoch += self.sim.time
            self._wall_start = self._wall_now()
        self.sim = Simulator(scenario, self.vehicle, self.sim_params, self.perturbation)
        self._last_outcome = None
        self._ground_truth = [(i, o.as_polygon(self.p.circle_sides)) for i, o in enumerate(scenario.obstacles)]
        # Where each walker starts, as a polygon: moved by its offset for each message.
        self._moving_truth = [m.shape.as_polygon(self.p.circle_sides) for m in scenario.moving_obstacles]
        self.ground_truth_pub.publish(self._true_obstacles(self._ground_truth))
        self._publish_moving_truth()
        if self.obstacles_pub is not None:
            self._publish_true_obstacles()
        if self.goal_pub is not None:
            self._publish_goal(scenario)
        self.get_logger().info(
            f'scenario {scenario.name!r}: {len(scenario.obstacles)} obstacles, '
            f'{len(scenario.moving_obstacles)} moving, start {scenario.start.tolist()}, goal {scenario.goal.tolist()}')
        self._publish_status()

    def _on_load_scenario(self, msg: String) -> None:
        """Load a new scenario (embedded name or YAML path) while running: for soak tests and demos."""
        try:
            self._load(load_scenario(msg.data))
        except ScenarioError as err:
            self.diag.count('rejected_scenarios')
            self.get_logger().error(f'scenario not loaded, keeping the current one: {err}')

    def _on_goal_status(self, msg: String) -> None:
        """End the run once the car stands after the planner gave the goal up (goal_unreachable)."""
        self.sim.give_up(msg.data == 'unreachable')

    def _stamp(self):
        return seconds_to_stamp(self.epoch + self.sim.time)

    def _on_cmd_vel(self, msg) -> None:
        """Apply a command at the moment it was sent, as a driver with a core of its own would.

        When this process was starved, physics first catches up to that moment (the stamp of a
        TwistStamped, the contract's send time; an unstamped command counts as sent now): a
        command sent on time never counts as late for the watchdog because the simulator ran late.
        """
        now = self._wall_now()
        stamped = isinstance(msg, TwistStamped)
        twist = msg.twist if stamped else msg
        sent = stamp_to_seconds(msg.header.stamp) if stamped else 0.0
        self._advance_to(min(sent, now) if sent > 0.0 else now)
        try:
            self.sim.command(twist.linear.x, twist.angular.z)
        except CommandRejected as err:
            self.diag.count('rejected_commands')
            self.get_logger().warning(f'cmd_vel rejected, braking: {err}', throttle_duration_sec=1.0)

    def _wall_now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _advance_to(self, wall: float) -> None:
        """Step physics up to a wall-clock time (the run's clock is the wall clock)."""
        behind = (wall - self._wall_start) - self.sim.time
        if behind > 0:
            self.sim.step(behind)

    def _catch_up(self) -> None:
        """Bring physics towards the wall clock, the commands already delivered first.

        Each command goes in at its own moment; then physics advances by at most a catch-up
        step: after a stall of this process, the commands sent meanwhile may still be on their
        way.
        """
        sub = self._cmd_sub
        with sub.handle:
            while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                self._on_cmd_vel(taken[0])
        self._advance_to(min(self._wall_now(), self._wall_start + self.sim.time + self.p.catch_up_step))

    def _on_physics(self) -> None:
        self._catch_up()
        self._publish_odom()
        if self.sim.outcome != self._last_outcome:
            self._publish_status()

    def _publish_odom(self) -> None:
        stamp = self._stamp()
        odometry = self.sim.odometry
        self.odom_pub.publish(self._odometry_bytes(stamp, odometry, self.sim.odometry_yaw_rate))
        if TFMessage is not None:
            self._publish_odom_tf(stamp, *odometry[[0, 1, 3]])
        self.true_odom_pub.publish(self._odometry_bytes(stamp, self.sim.state, self.sim.yaw_rate))

    def _odometry_bytes(self, stamp, state, yaw_rate: float) -> bytes:
        """Return the serialized Odometry of a state [x, y, v, theta] and its yaw rate.

        As bytes, 100 messages a second: cdr writes them several times faster than rclpy.
        """
        x, y, v, theta = (float(c) for c in state)
        return encode_odometry(stamp.sec, stamp.nanosec, self.p.odom_frame, self.p.base_frame, x, y, theta, v,
                               float(yaw_rate))

    def _on_scan(self) -> None:
        # A scan of the car where it truly is now, stamped now (unless its clock is perturbed):
        # not up to an odom period old.
        self._catch_up()
        scan = self.lidar.scan_data(self.sim.state[[0, 1, 3]], self.sim.obstacles, self.epoch + self.sim.time)
        self.scan_pub.publish(scan_to_msg(scan, 1.0 / self.lidar.params.rate))
        self._publish_moving_truth()

    def _on_imu(self) -> None:
        # One gyro: the IMU's yaw rate and heading are the ones the odometry integrates (its
        # bias included), as on a car whose odometry fuses the IMU's gyro.
        v, theta = self.sim.state[2], self.sim.odometry[3]
        stamp = self._stamp()
        self.imu_pub.publish(encode_imu(stamp.sec, stamp.nanosec, self.p.imu_frame, float(theta),
                                        float(self.sim.odometry_yaw_rate), float(self.sim.accel),
                                        float(v) * self.sim.yaw_rate, self.p.gravity))

    def _on_clock(self) -> None:
        self.clock_pub.publish(Clock(clock=self._stamp()))

    def _true_obstacles(self, polygons) -> bytes:
        stamp = self._stamp()
        return encode_obstacles(polygons, stamp.sec, stamp.nanosec, self.p.odom_frame)

    def _moving_polygons(self, first_id: int) -> list:
        """Return (id, polygon) of each walker where it is now, the ids from `first_id` on in the scenario's order."""
        return [(first_id + k, polygon.translated(offset))
                for k, (polygon, offset) in enumerate(zip(self._moving_truth, self.sim.moving_offsets()))]

    def _publish_moving_truth(self) -> None:
        """Publish the walkers where they are now on sim/ground_truth_moving (nothing for a static scenario)."""
        if self._moving_truth:
            self.moving_truth_pub.publish(self._true_obstacles(self._moving_polygons(0)))

    def _publish_true_obstacles(self) -> None:
        """Publish every true obstacle where it is now on `obstacles`, the walkers' ids after the static ones'."""
        polygons = self._ground_truth
        if self._moving_truth:
            polygons = polygons + self._moving_polygons(len(polygons))
        self.obstacles_pub.publish(self._true_obstacles(polygons))

    def _publish_goal(self, scenario) -> None:
        """Publish the scenario's goal on goal_pose: in simulation the sim is the user.

        Latched, and repeated with the status, so that volatile subscribers (RViz-style) get it
        too.
        """
        goal = PoseStamped()
        goal.header.stamp = self._stamp()
        goal.header.frame_id = self.p.odom_frame
        goal.pose.position.x, goal.pose.position.y = float(scenario.goal[0]), float(scenario.goal[1])
        goal.pose.orientation = yaw_to_quaternion(float(scenario.goal[2]))
        self._goal_msg = goal
        self.goal_pub.publish(goal)

    def _publish_status(self) -> None:
        outcome = self.sim.outcome
        failed = outcome in CONTACT_OR_OUT
        if outcome != self._last_outcome:
            report = (f'outcome: {outcome.value} at t={self.sim.run_time:.2f} s of the run, '
                      f'min clearance {self.sim.min_clearance:.3f} m')
            if failed:
                self.get_logger().error(report)
            else:
                self.get_logger().info(report)
            self._last_outcome = outcome
        self.status_pub.publish(String(data=outcome.value))
        if self.goal_pub is not None:
            self.goal_pub.publish(self._goal_msg)
        self.diag.set('outcome', outcome.value)
        self.diag.set('sim_time_s', self.sim.time)
        self.diag.set('run_time_s', self.sim.run_time)
        self.diag.set('min_clearance_m', self.sim.min_clearance)
        if self._moving_truth:
            self.diag.set('moving_min_clearance_m', self.sim.min_moving_clearance)
        self.diag.set('watchdog_stops', self.sim.watchdog_stops)
        self.diag.set('speed_mps', float(self.sim.state[2]))
        self.diag.set('odom_error_m', self.sim.odometry_error)
        level = DiagnosticStatus.ERROR if failed \
            else DiagnosticStatus.WARN if self.sim.braking and outcome is Outcome.RUNNING else DiagnosticStatus.OK
        self.diag.status(level, outcome.value + (' (watchdog braking)' if self.sim.braking else ''))

    def _setup_tf(self, lidar: LidarParams) -> None:
        self.tf_pub = self.create_publisher(TFMessage, 'tf', RELIABLE_QOS)
        static_pub = self.create_publisher(TFMessage, 'tf_static', LATCHED_QOS)
        t = TransformStamped()
        t.header.stamp = self._stamp()
        t.header.frame_id = self.p.base_frame
        t.child_frame_id = lidar.frame_id
        t.transform.translation.x, t.transform.translation.y = lidar.mount_x, lidar.mount_y
        t.transform.rotation = yaw_to_quaternion(lidar.mount_yaw)
        static_pub.publish(TFMessage(transforms=[t]))
        self._static_tf_pub = static_pub

    def _publish_odom_tf(self, stamp, x: float, y: float, theta: float) -> None:
        t = TransformStamped()
        t.header.stamp, t.header.frame_id = stamp, self.p.odom_frame
        t.child_frame_id = self.p.base_frame
        t.transform.translation.x, t.transform.translation.y = float(x), float(y)
        t.transform.rotation = yaw_to_quaternion(float(theta))
        self.tf_pub.publish(TFMessage(transforms=[t]))


def main(args=None) -> None:
    spin_node(AckermannSim, args)


if __name__ == '__main__':
    main()
