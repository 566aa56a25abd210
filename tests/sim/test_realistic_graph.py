"""The stack in the real graph drives to the goal in a simulator with the `realistic` profile.

Perception, planner and controller get what a real car gives them: noisy, mis-mounted scans
with dropouts and mixed pixels, stamps off, drifting odometry, a lagging speed and late commands.
The planner node's plan keeps its contract on the way: in the odom frame, stamped forward in
time, with its target, and one pose (hold) past the goal. The car's speed response, identified
from the commands and odometry as a user would from a bag, is the profile's.
"""
import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Odometry, Path
from std_msgs.msg import String

from nmpcb_bag.check import vehicle_from_config
from nmpcb_common.config import config_path, profile_path
from nmpcb_common.msgconv import stamp_to_seconds
from nmpcb_common.node import LATCHED_QOS
from nmpcb_common.response import identify
from nmpcb_evaluation.testing import AROUND_THE_ROCK, TEST_CONTROLLER_PARAMS, Graph

# realistic.yaml's perturbation.odom_scale_error, command_latency and speed_time_constant.
ODOM_SCALE_ERROR = 0.02
COMMAND_LATENCY = 0.05
SPEED_TIME_CONSTANT = 0.15


def position(msg: Odometry) -> np.ndarray:
    return np.array([msg.pose.pose.position.x, msg.pose.pose.position.y])


def test_the_stack_drives_past_an_obstacle_to_the_goal_under_the_realistic_profile(tmp_path):
    scenario = tmp_path / 'around_the_rock.yaml'
    scenario.write_text(AROUND_THE_ROCK)
    with Graph(log_dir=tmp_path) as graph:
        graph.subscribe('odom', Odometry)
        graph.subscribe('sim/ground_truth_odom', Odometry)
        graph.subscribe('cmd_vel', TwistStamped)
        graph.start('ackermann_sim', 'nmpcb_sim.sim_node', params={'scenario': str(scenario)},
                    profile=profile_path('realistic'))
        graph.start('scan_to_polygons', 'nmpcb_perception.perception_node')
        graph.start('neural_dubins_planner', 'nmpcb_planner.neural_dubins_node')
        graph.start('mpc_controller', 'nmpcb_controller.controller_node', params=TEST_CONTROLLER_PARAMS)
        plan = graph.wait_for('plan', Path, lambda m: len(m.poses) > 1, timeout=30)
        assert plan.header.frame_id == 'odom'
        assert np.all(np.diff([stamp_to_seconds(p.header.stamp) for p in plan.poses]) > 0)
        graph.wait_for('plan/target', PoseStamped, timeout=5)
        status = graph.wait_for('sim/status', String, lambda m: m.data != 'running', timeout=120,
                                qos=LATCHED_QOS)
        assert status.data == 'goal_reached'          # a contact would have ended it as 'collision'
        graph.wait_for('plan', Path, lambda m: len(m.poses) == 1, timeout=5)
        odometry = graph.messages('odom', Odometry)
        truth = graph.messages('sim/ground_truth_odom', Odometry)[-1]
        commands = graph.messages('cmd_vel', TwistStamped)
    odom = odometry[-1]
    start = np.zeros(2)
    # The odometry drifted: it has the car about the scale error farther from the start than it is.
    driven = np.linalg.norm(position(truth) - start)
    assert np.linalg.norm(position(odom) - start) - driven > 0.5 * ODOM_SCALE_ERROR * driven

    response = identify([stamp_to_seconds(c.header.stamp) for c in commands], [c.twist.linear.x for c in commands],
                        [stamp_to_seconds(o.header.stamp) for o in odometry],
                        [o.twist.twist.linear.x for o in odometry],
                        vehicle_from_config(config_path('sim_paper')).max_accel)
    # One speed-up and one stop tell the two apart less well than a longer drive (`nmpcb check` on
    # a demo's bag of this profile: 0.05 s and 0.15 s), their sum (how late the car follows) well.
    assert response.dead_time + response.time_constant == pytest.approx(COMMAND_LATENCY + SPEED_TIME_CONSTANT,
                                                                         abs=0.04)
    assert 0.5 * SPEED_TIME_CONSTANT <= response.time_constant <= 1.5 * SPEED_TIME_CONSTANT
    assert response.odometry_scale == pytest.approx(1 + ODOM_SCALE_ERROR, abs=0.012)
