"""The planner node in a real graph.

The node's answers to a goal inside an obstacle and to an odometry jump. Its drive to the goal,
and its plan's contract on the way, are in tests/sim/test_realistic_graph.py and the demo's test.
"""
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry, Path

from nmpcb_common.msgconv import yaw_to_quaternion
from nmpcb_evaluation.testing import AROUND_THE_ROCK, Graph


def _diagnostic(msg, key):
    values = {kv.key: kv.value for status in msg.status for kv in status.values}
    return values.get(key)


def test_goal_inside_an_obstacle_is_refused(tmp_path):
    scenario = tmp_path / 'around_the_rock.yaml'
    scenario.write_text(AROUND_THE_ROCK)
    with Graph() as graph:
        graph.start('ackermann_sim', 'nmpcb_sim.sim_node',
                    params={'scenario': str(scenario), 'publish_ground_truth_obstacles': True,
                            'publish_goal': False})
        graph.start('dubins_planner', 'nmpcb_planner.dubins_node')
        graph.wait_for('odom', Odometry, timeout=20)
        goal_pub = graph.publisher('goal_pose', PoseStamped)
        goal = PoseStamped()
        goal.header.frame_id = 'odom'
        goal.pose.position.x, goal.pose.position.y = 18.0, 0.3
        goal.pose.orientation = yaw_to_quaternion(0.0)
        refused = None
        for _ in range(10):
            goal_pub.publish(goal)
            try:
                refused = graph.wait_for('diagnostics', DiagnosticArray,
                                         lambda m: _diagnostic(m, 'goals_refused') == '1', timeout=2)
                break
            except AssertionError:
                continue
        assert refused is not None
        held = graph.wait_for('plan', Path, timeout=5)
        assert len(held.poses) == 1             # refused: the car is held where it is


def test_an_odometry_jump_starts_a_new_episode_from_where_the_car_now_is():
    """A sim loading a new scenario with the same goal (every line scenario's) teleports the car.

    The planner must plan from the new pose, not go on with the old episode.
    """
    with Graph() as graph:
        graph.start('neural_dubins_planner', 'nmpcb_planner.neural_dubins_node',
                    params={'goal': [40.0, 0.0, 0.0]})
        odom_pub = graph.publisher('odom', Odometry)

        def odom_at(x, y):
            msg = Odometry()
            msg.header.frame_id, msg.child_frame_id = 'odom', 'base_link'
            msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
            msg.pose.pose.orientation = yaw_to_quaternion(0.0)
            return msg

        def plan_from(x, y):
            for _ in range(50):
                odom_pub.publish(odom_at(x, y))
                try:
                    return graph.wait_for('plan', Path, lambda m: len(m.poses) > 1 and np.hypot(
                        m.poses[0].pose.position.x - x, m.poses[0].pose.position.y - y) < 0.5, timeout=0.2)
                except AssertionError:
                    continue
            raise AssertionError(f'no plan from ({x}, {y})')

        plan_from(0.0, 0.0)
        plan_from(5.0, 10.0)
        graph.wait_for('diagnostics', DiagnosticArray, lambda m: _diagnostic(m, 'odom_jumps') == '1', timeout=5)
