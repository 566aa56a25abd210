"""The stack in the real graph drives to the goal in a simulator with the `realistic` profile.

Perception, planner and controller get what a real car gives them: noisy, mis-mounted scans
with dropouts and mixed pixels, stamps off, drifting odometry, a lagging speed and late commands.
The planner node's plan keeps its contract on the way: in the odom frame, stamped forward in
time, with its target, and one pose (hold) past the goal.
"""
import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry, Path
from std_msgs.msg import String

from nmpcb_common.config import profile_path
from nmpcb_common.msgconv import stamp_to_seconds
from nmpcb_common.node import LATCHED_QOS
from nmpcb_evaluation.testing import AROUND_THE_ROCK, TEST_CONTROLLER_PARAMS, Graph

# realistic.yaml's perturbation.odom_scale_error: the odometry runs that much long.
ODOM_SCALE_ERROR = 0.02


def position(msg: Odometry) -> np.ndarray:
    return np.array([msg.pose.pose.position.x, msg.pose.pose.position.y])


def test_the_stack_drives_past_an_obstacle_to_the_goal_under_the_realistic_profile(tmp_path):
    scenario = tmp_path / 'around_the_rock.yaml'
    scenario.write_text(AROUND_THE_ROCK)
    with Graph(domain_id=87, log_dir=tmp_path) as graph:
        graph.subscribe('odom', Odometry)
        graph.subscribe('sim/ground_truth_odom', Odometry)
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
        odom = graph.messages('odom', Odometry)[-1]
        truth = graph.messages('sim/ground_truth_odom', Odometry)[-1]
    start = np.zeros(2)
    # The odometry drifted: it has the car about the scale error farther from the start than it is.
    driven = np.linalg.norm(position(truth) - start)
    assert np.linalg.norm(position(odom) - start) - driven > 0.5 * ODOM_SCALE_ERROR * driven
