"""Pausing the car in the running graph: the controller's lifecycle and its `enable` service.

Deactivating the controller (or disabling it) mid-drive stops the car within its braking
distance and holds it; activating (enabling) again lets it go on to the goal.
"""
import time

import pytest
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from nav_msgs.msg import Odometry
from std_msgs.msg import String
from std_srvs.srv import SetBool

from nmpcb_common.msgconv import stamp_to_seconds
from nmpcb_common.node import LATCHED_QOS
from nmpcb_evaluation.testing import TEST_CONTROLLER_PARAMS, Graph

CAR_MAX_ACCEL = 2.0     # sim_paper.yaml vehicle.max_accel
STOP_SLACK_S = 0.35     # a control period, the transport, and the sim's 50 Hz physics
HOLD_S = 2.0

SCENARIO = """
name: pause_and_go
bounds: [-10, -15, 40, 15]
start: [0.0, 0.0, 0.0]
goal: [30.0, 0.0, 0.0]
goal_tolerance: 1.0
time_limit: 90.0
obstacles:
  - {type: circle, center: [22.0, 2.5], radius: 1.5}
"""


def change_state(graph, transition: int) -> None:
    request = ChangeState.Request()
    request.transition.id = transition
    assert graph.call('mpc_controller/change_state', ChangeState, request).success


def set_enabled(graph, enabled: bool) -> None:
    assert graph.call('mpc_controller/enable', SetBool, SetBool.Request(data=enabled)).success


def assert_stops_within_braking_distance(graph, pause, resume) -> None:
    """Pause at speed, check the stop against the car's braking, hold, and resume."""
    graph.wait_for('odom', Odometry, lambda m: m.twist.twist.linear.x > 1.5, timeout=60)
    pause()
    paused = time.time()                 # the clock the sim stamps odometry with
    graph.wait_for('odom', Odometry, lambda m: m.twist.twist.linear.x == 0.0, timeout=10)
    time.sleep(HOLD_S)
    after = [(stamp_to_seconds(m.header.stamp), m.pose.pose.position.x, m.twist.twist.linear.x)
             for m in graph.messages('odom', Odometry) if stamp_to_seconds(m.header.stamp) >= paused]
    speed_at_pause, x_at_pause = after[0][2], after[0][1]
    stopped_at, x_stopped = next((t, x) for t, x, v in after if v == 0.0)
    assert stopped_at - paused < STOP_SLACK_S + speed_at_pause / CAR_MAX_ACCEL
    braking = speed_at_pause ** 2 / (2 * CAR_MAX_ACCEL)
    assert x_stopped - x_at_pause < braking + speed_at_pause * STOP_SLACK_S
    held = [v for t, _, v in after if t > stopped_at + 0.5]
    assert held and max(abs(v) for v in held) == 0.0           # and it stays stopped
    resume()
    graph.wait_for('odom', Odometry, lambda m: m.twist.twist.linear.x > 0.5, timeout=10)


@pytest.mark.slow
def test_deactivating_then_disabling_the_controller_stops_the_car_which_then_reaches_the_goal(tmp_path):
    scenario = tmp_path / 'pause_and_go.yaml'
    scenario.write_text(SCENARIO)
    with Graph() as graph:
        graph.start('ackermann_sim', 'nmpcb_sim.sim_node',
                    params={'scenario': str(scenario), 'publish_ground_truth_obstacles': True})
        graph.start('dubins_planner', 'nmpcb_planner.dubins_node')
        graph.start('mpc_controller', 'nmpcb_controller.controller_node', params=TEST_CONTROLLER_PARAMS)
        graph.subscribe('odom', Odometry)
        assert graph.call('mpc_controller/get_state', GetState, GetState.Request()).current_state.label == 'active'
        assert_stops_within_braking_distance(
            graph, lambda: change_state(graph, Transition.TRANSITION_DEACTIVATE),
            lambda: change_state(graph, Transition.TRANSITION_ACTIVATE))
        assert_stops_within_braking_distance(graph, lambda: set_enabled(graph, False),
                                             lambda: set_enabled(graph, True))
        status = graph.wait_for('sim/status', String, lambda m: m.data != 'running', timeout=80, qos=LATCHED_QOS)
        assert status.data == 'goal_reached'
