"""The mpc_controller node in a real graph.

With the sim past an obstacle to the goal, and alone with odometry fed (then withheld) by the
test.
"""
import time

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Odometry, Path
from std_msgs.msg import String

from nmpcb_common.msgconv import seconds_to_stamp, yaw_to_quaternion
from nmpcb_common.node import LATCHED_QOS
from nmpcb_evaluation.testing import TEST_CONTROLLER_PARAMS, Graph

SCENARIO = """
name: pass_the_box
bounds: [-10, -15, 45, 15]
start: [0.0, 0.0, 0.0]
goal: [30.0, 0.0, 0.0]
goal_tolerance: 1.0
time_limit: 40.0
obstacles:
  - {type: polygon, vertices: [[14, 1.0], [17, 1.0], [17, 4], [14, 4]]}
"""


def controller_counters(msg) -> dict:
    """Return the controller's diagnostics values in a DiagnosticArray, by key ({} when it is not in it)."""
    for status in msg.status:
        if status.name.endswith('mpc_controller'):
            return {kv.key: kv.value for kv in status.values}
    return {}


def straight_plan(graph, start_x, goal_x, speed, y=0.0) -> Path:
    """Return a time-parametrised straight line at `speed`, stamped from now on the probe's clock."""
    now = graph.node.get_clock().now().nanoseconds * 1e-9
    msg = Path()
    msg.header.frame_id = 'odom'
    msg.header.stamp = seconds_to_stamp(now)
    for x in np.arange(start_x, goal_x + 1e-9, 0.5):
        pose = PoseStamped()
        pose.header.frame_id = 'odom'
        pose.header.stamp = seconds_to_stamp(now + (x - start_x) / speed)
        pose.pose.position.x, pose.pose.position.y = float(x), y
        pose.pose.orientation = yaw_to_quaternion(0.0)
        msg.poses.append(pose)
    return msg


def test_drives_past_an_obstacle_to_the_goal_without_contact(tmp_path):
    scenario = tmp_path / 'pass_the_box.yaml'
    scenario.write_text(SCENARIO)
    with Graph() as graph:
        graph.start('ackermann_sim', 'nmpcb_sim.sim_node',
                    params={'scenario': str(scenario), 'publish_ground_truth_obstacles': True})
        graph.start('mpc_controller', 'nmpcb_controller.controller_node', params=TEST_CONTROLLER_PARAMS)
        graph.wait_for('odom', Odometry, timeout=20)
        graph.wait_for('cmd_vel', TwistStamped, timeout=30)      # the controller is up
        plan_pub = graph.publisher('plan', Path)
        plan_pub.publish(straight_plan(graph, 0.0, 30.0, speed=3.0))
        assert len(graph.wait_for('local_plan', Path, timeout=10).poses) == 12   # N + 1
        status = graph.wait_for('sim/status', String, lambda m: m.data != 'running', timeout=40,
                                qos=LATCHED_QOS)
        assert status.data == 'goal_reached'          # a contact would have ended it as 'collision'


def test_brakes_when_odometry_or_obstacle_sets_stop():
    from visualization_msgs.msg import MarkerArray

    from nmpcb_common.marker_cdr import encode_obstacles
    from nmpcb_common.node import LATEST_QOS

    with Graph() as graph:
        graph.start('mpc_controller', 'nmpcb_controller.controller_node', params=TEST_CONTROLLER_PARAMS)
        odom_pub = graph.publisher('odom', Odometry)
        plan_pub = graph.publisher('plan', Path)
        obstacles_pub = graph.publisher('obstacles', MarkerArray, LATEST_QOS)
        feeding = {'odom': True, 'obstacles': True, 'x': 0.0}

        def feed():
            if feeding['odom']:
                msg = Odometry()
                msg.header.frame_id, msg.child_frame_id = 'odom', 'base_link'
                msg.pose.pose.position.x = feeding['x']
                msg.pose.pose.orientation.w = 1.0
                msg.twist.twist.linear.x = 2.0
                odom_pub.publish(msg)
                feeding['x'] += 0.1
        graph.node.create_timer(0.05, feed)
        # An empty world, as perception would say it every scan.
        graph.node.create_timer(0.1, lambda: feeding['obstacles'] and obstacles_pub.publish(
            encode_obstacles([], 0, 0, 'odom')))
        graph.wait_for('cmd_vel', TwistStamped, timeout=30)
        plan_pub.publish(straight_plan(graph, 0.0, 60.0, speed=2.0))
        for source, timeout in (('obstacles', 0.5), ('odom', 0.3)):     # obstacles_max_age, odom_timeout
            graph.wait_for('cmd_vel', TwistStamped, lambda m: m.twist.linear.x > 1.0, timeout=10)
            feeding[source] = False
            stopped_feeding = time.monotonic()
            graph.wait_for('cmd_vel', TwistStamped, lambda m: m.twist.linear.x == 0.0, timeout=2.0)
            assert time.monotonic() - stopped_feeding < timeout + 0.12 + 0.25, source   # + the timer's + slack
            # And it stays braked while they are missing.
            later = graph.wait_for('cmd_vel', TwistStamped, timeout=2.0)
            assert later.twist.linear.x == 0.0 and later.header.frame_id == 'base_link'
            feeding[source] = True


def test_damaged_and_unusable_obstacle_sets_are_counted():
    from diagnostic_msgs.msg import DiagnosticArray
    from visualization_msgs.msg import MarkerArray

    from nmpcb_common.geometry import ConvexPolygon
    from nmpcb_common.marker_cdr import encode_obstacles
    from nmpcb_common.node import LATEST_QOS, RELIABLE_QOS

    with Graph() as graph:
        graph.start('mpc_controller', 'nmpcb_controller.controller_node', params=TEST_CONTROLLER_PARAMS)
        graph.wait_for('cmd_vel', TwistStamped, timeout=30)
        obstacles = graph.publisher('obstacles', MarkerArray, LATEST_QOS)
        box = ConvexPolygon(np.array([[5.0, -1.0], [6.0, -1.0], [6.0, 1.0], [5.0, 1.0]]))
        good = encode_obstacles([(1, box)], 0, 0, 'odom')
        sliver = bytearray(good)
        sliver[-200:-100] = bytes(100)                         # a polygon whose points collapse
        # Keep-last-1 topic: one at a time, so that none replaces another unread.
        for data in (good, good[:len(good) // 2], bytes(sliver)):   # good, cut short, unusable
            obstacles.publish(data)
            time.sleep(0.5)
        seen = graph.wait_for('diagnostics', DiagnosticArray,
                              lambda m: controller_counters(m).get('obstacles_rejected') == '1', timeout=10,
                              qos=RELIABLE_QOS)
        assert controller_counters(seen).get('obstacles_malformed') == '1'


def test_damaged_odometry_and_plans_are_counted_and_the_car_brakes():
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import serialize_message

    from nmpcb_common.node import LATEST_QOS, RELIABLE_QOS

    with Graph() as graph:
        graph.start('mpc_controller', 'nmpcb_controller.controller_node', params=TEST_CONTROLLER_PARAMS)
        graph.wait_for('cmd_vel', TwistStamped, timeout=30)
        odom = graph.publisher('odom', Odometry, RELIABLE_QOS)
        plan = graph.publisher('plan', Path, LATEST_QOS)
        whole_odom = serialize_message(Odometry())
        whole_plan = serialize_message(straight_plan(graph, 0.0, 20.0, 2.0))
        for _ in range(10):      # over 3 s: the new publishers are matched within it
            odom.publish(whole_odom[:len(whole_odom) // 2])       # cut short
            plan.publish(whole_plan[:-9])
            time.sleep(0.3)
        seen = graph.wait_for('diagnostics', DiagnosticArray,
                              lambda m: int(controller_counters(m).get('odom_malformed', 0)) > 0
                              and int(controller_counters(m).get('plan_malformed', 0)) > 0,
                              timeout=10, qos=RELIABLE_QOS)
        # Neither a state nor a plan came through: the controller holds the car braked.
        assert int(controller_counters(seen).get('odom_stale', 0)) > 0
        command = graph.wait_for('cmd_vel', TwistStamped, timeout=5)
        assert command.twist.linear.x == 0.0
