"""The ackermann_sim node as a driver stand-in: real process, real topics."""
import math
import os
import signal
import subprocess
import sys
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, LaserScan
from std_msgs.msg import String
from visualization_msgs.msg import Marker, MarkerArray

from nmpcb_bringup.launcher import ros_environment
from nmpcb_common.msgconv import quaternion_to_yaw
from nmpcb_common.node import LATCHED_QOS
from nmpcb_evaluation.testing import Graph

SCENARIO = """
name: wall_ahead
bounds: [-50, -50, 80, 50]
start: [0.0, 0.0, 0.0]
goal: [70.0, 0.0, 0.0]
obstacles:
  - {type: polygon, vertices: [[20, -10], [22, -10], [22, 10], [20, 10]]}
"""


@pytest.fixture
def scenario_file(tmp_path):
    path = tmp_path / 'wall_ahead.yaml'
    path.write_text(SCENARIO)
    return str(path)


class Commander:
    """Publishes cmd_vel at 20 Hz from a background timer of the probe node."""

    def __init__(self, graph):
        self.node = graph.node
        self.pub = graph.publisher('cmd_vel', TwistStamped)
        self.speed, self.yaw_rate, self.active = 0.0, 0.0, True
        graph.node.create_timer(0.05, self._tick)

    def _tick(self):
        if self.active:
            msg = TwistStamped()
            msg.header.stamp = self.node.get_clock().now().to_msg()     # the send time, as the contract says
            msg.twist.linear.x, msg.twist.angular.z = self.speed, self.yaw_rate
            self.pub.publish(msg)


def speed_of(m):
    return m.twist.twist.linear.x


def test_scripted_commands_move_the_car_and_the_scan_sees_the_wall(scenario_file):
    with Graph() as graph:
        graph.start('ackermann_sim', 'nmpcb_sim.sim_node', params={'scenario': scenario_file})
        graph.wait_for('odom', Odometry, timeout=15)
        cmd = Commander(graph)
        cmd.speed = 2.0
        odom = graph.wait_for('odom', Odometry, lambda m: abs(speed_of(m) - 2.0) < 0.01, timeout=10)
        x0, t0 = odom.pose.pose.position.x, time.monotonic()
        later = graph.wait_for('odom', Odometry, lambda m: m.pose.pose.position.x > x0 + 2.0, timeout=5)
        assert abs(later.pose.pose.position.y) < 1e-6
        assert abs(speed_of(later) - 2.0) < 0.01
        assert time.monotonic() - t0 == pytest.approx(1.0, abs=0.5)   # 2 m at 2 m/s

        cmd.yaw_rate = 0.2
        turning = graph.wait_for('odom', Odometry, lambda m: abs(m.twist.twist.angular.z - 0.2) < 1e-3, timeout=5)
        assert quaternion_to_yaw(turning.pose.pose.orientation) > 0.0

        cmd.speed, cmd.yaw_rate = 0.0, 0.0
        graph.wait_for('odom', Odometry, lambda m: abs(speed_of(m)) < 1e-9, timeout=5)
        since = time.monotonic()
        stopped = graph.wait_for('odom', Odometry, since=since)
        scan = graph.wait_for('scan', LaserScan, since=since + 0.05)
        x, y = stopped.pose.pose.position.x, stopped.pose.pose.position.y
        yaw = quaternion_to_yaw(stopped.pose.pose.orientation)
        # The beam that points along +x in odom hits the wall face at x = 20.
        lx, ly = x + 1.5 * math.cos(yaw), y + 1.5 * math.sin(yaw)
        beam = round((-yaw - scan.angle_min) / scan.angle_increment)
        assert scan.ranges[beam] == pytest.approx(20.0 - lx, abs=0.1)
        assert len(scan.ranges) == 360 and scan.header.frame_id == 'laser'
        assert any(math.isinf(r) and r > 0 for r in scan.ranges)   # REP-117: no return is +Inf
        assert abs(ly) < 10  # the beam lands on the wall, not past its end


def test_the_imu_is_the_gyro_the_odometry_integrates_bias_and_all(scenario_file):
    bias = 0.05
    with Graph() as graph:
        graph.start('ackermann_sim', 'nmpcb_sim.sim_node',
                    params={'scenario': scenario_file, 'perturbation.odom_yaw_rate_bias': bias})
        graph.wait_for('odom', Odometry, timeout=15)
        cmd = Commander(graph)
        cmd.speed = 1.0
        graph.wait_for('odom', Odometry, lambda m: abs(speed_of(m) - 1.0) < 0.01, timeout=10)
        since = time.monotonic()
        imu = graph.wait_for('imu/data', Imu, since=since)
        odom = graph.wait_for('odom', Odometry, since=since)
        truth = graph.wait_for('sim/ground_truth_odom', Odometry, since=since)
        # Driving straight: the odometry's gyro reads its bias, and its heading drifts by it.
        assert imu.angular_velocity.z == pytest.approx(bias, abs=1e-9)
        assert odom.twist.twist.angular.z == pytest.approx(bias, abs=1e-9)
        assert abs(truth.twist.twist.angular.z) < 1e-9
        heading = quaternion_to_yaw(imu.orientation)
        assert heading > 0.0 and heading == pytest.approx(quaternion_to_yaw(odom.pose.pose.orientation), abs=0.02)
        assert abs(quaternion_to_yaw(truth.pose.pose.orientation)) < 1e-9


def test_watchdog_stops_the_car_when_commands_stop(scenario_file):
    with Graph() as graph:
        graph.start('ackermann_sim', 'nmpcb_sim.sim_node', params={'scenario': scenario_file})
        graph.wait_for('odom', Odometry, timeout=15)
        cmd = Commander(graph)
        cmd.speed = 2.0
        graph.wait_for('odom', Odometry, lambda m: speed_of(m) > 1.99, timeout=10)
        cmd.active = False
        silence = time.monotonic()
        braking = graph.wait_for('odom', Odometry, lambda m: speed_of(m) < 1.95, timeout=3)
        assert braking is not None
        assert time.monotonic() - silence < 0.2 + 0.3
        graph.wait_for('odom', Odometry, lambda m: speed_of(m) == 0.0, timeout=0.2 + 1.0 + 1.0)
        assert time.monotonic() - silence < 0.2 + 2.0 / 2.0 + 0.6


def test_a_starved_simulator_does_not_mistake_commands_sent_on_time_for_late_ones(scenario_file):
    with Graph() as graph:
        sim = graph.start('ackermann_sim', 'nmpcb_sim.sim_node', params={'scenario': scenario_file})
        graph.wait_for('odom', Odometry, timeout=15)
        cmd = Commander(graph)
        cmd.speed = 2.0
        graph.wait_for('odom', Odometry, lambda m: speed_of(m) > 1.99, timeout=10)
        for _ in range(3):          # the sim's process is not scheduled for longer than the watchdog
            os.kill(sim.pid, signal.SIGSTOP)
            time.sleep(0.5)
            os.kill(sim.pid, signal.SIGCONT)
            time.sleep(0.5)
        since = time.monotonic()
        diag = graph.wait_for('diagnostics', DiagnosticArray, lambda m: any(
            s.name.endswith('ackermann_sim') for s in m.status), timeout=5, since=since)
        values = {kv.key: kv.value for s in diag.status for kv in s.values}
        assert values['watchdog_stops'] == '0'
        assert min(speed_of(m) for m in graph.messages('odom', Odometry)[-20:]) > 1.99


def test_bad_commands_are_counted_and_brake_the_car(scenario_file):
    with Graph() as graph:
        graph.start('ackermann_sim', 'nmpcb_sim.sim_node', params={'scenario': scenario_file})
        graph.wait_for('odom', Odometry, timeout=15)
        cmd = Commander(graph)
        cmd.speed = 2.0
        graph.wait_for('odom', Odometry, lambda m: speed_of(m) > 1.99, timeout=10)
        cmd.speed = float('nan')
        graph.wait_for('odom', Odometry, lambda m: speed_of(m) < 1.0, timeout=2)

        def counted(msg):
            values = {kv.key: kv.value for s in msg.status for kv in s.values}
            return int(values.get('rejected_commands', 0)) >= 3
        graph.wait_for('diagnostics', DiagnosticArray, counted, timeout=3)


def test_collision_is_reported_and_stops_the_car(scenario_file):
    with Graph() as graph:
        graph.start('ackermann_sim', 'nmpcb_sim.sim_node',
                    params={'scenario': scenario_file, 'publish_ground_truth_obstacles': True})
        markers = graph.wait_for('obstacles', MarkerArray, timeout=15)
        assert markers.markers[0].action == Marker.DELETEALL
        strip = markers.markers[1]
        assert strip.type == Marker.LINE_STRIP and strip.points[0] == strip.points[-1]
        cmd = Commander(graph)
        cmd.speed = 4.0
        graph.wait_for('sim/status', String, lambda m: m.data == 'collision', timeout=20)
        stopped = graph.wait_for('odom', Odometry, since=time.monotonic())
        assert speed_of(stopped) == 0.0
        front = stopped.pose.pose.position.x + 4.6 - 0.8
        assert front == pytest.approx(20.0, abs=0.1)


def test_malformed_scenario_fails_at_start_naming_file_and_field(tmp_path, ros_domain):
    bad = tmp_path / 'broken.yaml'
    bad.write_text('start: [0, 0, 0]\ngoal: [1, 1]\n')
    proc = subprocess.run([sys.executable, '-m', 'nmpcb_sim.sim_node', '--ros-args', '-p', f'scenario:={bad}'],
                          env=ros_environment(domain_id=ros_domain), capture_output=True, text=True, timeout=30)
    assert proc.returncode != 0
    assert str(bad) in proc.stderr + proc.stdout and "'goal'" in proc.stderr + proc.stdout


def test_unknown_parameters_are_reported(ros_domain):
    proc = subprocess.Popen([sys.executable, '-m', 'nmpcb_sim.sim_node', '--ros-args', '-p', 'lidar.beems:=10'],
                            env=ros_environment(domain_id=ros_domain), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        out = ''
        deadline = time.monotonic() + 20
        while 'scenario' not in out and time.monotonic() < deadline:
            out += proc.stdout.readline()
        assert "unknown parameter 'lidar.beems'" in out
    finally:
        proc.terminate()
        proc.wait(10)


def test_a_new_scenario_restarts_the_car_with_continuous_stamps(scenario_file):
    from geometry_msgs.msg import PoseStamped

    from nmpcb_common.msgconv import stamp_to_seconds
    from nmpcb_sim.generators import load_scenario
    with Graph() as graph:
        graph.start('ackermann_sim', 'nmpcb_sim.sim_node', params={'scenario': scenario_file})
        first = graph.wait_for('odom', Odometry, timeout=15)
        goal = graph.wait_for('goal_pose', PoseStamped, since=0.0, timeout=5)
        assert goal.pose.position.x == 70.0
        # The true obstacles: latched, once per scenario (DELETEALL + one strip per obstacle).
        truth = graph.wait_for('sim/ground_truth', MarkerArray, since=0.0, timeout=5, qos=LATCHED_QOS)
        assert len(truth.markers) == 2
        loader = graph.publisher('sim/load_scenario', String)
        time.sleep(0.5)
        loader.publish(String(data='default'))
        moved = graph.wait_for('odom', Odometry, lambda m: abs(m.pose.pose.position.x - 5.0) < 1e-6, timeout=5)
        assert stamp_to_seconds(moved.header.stamp) > stamp_to_seconds(first.header.stamp)
        graph.wait_for('goal_pose', PoseStamped, lambda m: m.pose.position.x == 45.0, timeout=5, since=0.0)
        default_count = len(load_scenario('default').obstacles) + 1
        graph.wait_for('sim/ground_truth', MarkerArray, lambda m: len(m.markers) == default_count, since=0.0,
                       timeout=5, qos=LATCHED_QOS)
        time.sleep(1.0)
        assert len(graph.messages('sim/ground_truth', MarkerArray)) == 2
        loader.publish(String(data='/no/such/scenario.yaml'))

        def rejected(msg):
            return any(kv.key == 'rejected_scenarios' for s in msg.status for kv in s.values)
        graph.wait_for('diagnostics', DiagnosticArray, rejected, timeout=5)
