"""A walker walks into the standing car in the simulator; the recording says so, apart from a collision."""
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from nmpcb_bag.check import check_run, load_run, vehicle_from_config
from nmpcb_common.config import config_path
from nmpcb_evaluation.testing import Graph

# A walker 3 m beside the car's side walks into it; a box walks to and fro far ahead.
SCENARIO = """
name: struck
bounds: [-50, -50, 80, 50]
start: [0.0, 0.0, 0.0]
goal: [60.0, 0.0, 0.0]
moving_obstacles:
  - {type: circle, center: [1.5, 4.0], radius: 0.4, velocity: [0.0, -1.0], delay: 0.5}
  - {type: polygon, vertices: [[40, 5], [41, 5], [41, 6], [40, 6]], path: [[40.5, -5.5]], speed: 1.0, at_end: reverse}
"""


def test_a_walker_walking_into_the_standing_car_is_recorded_and_checked_apart(tmp_path):
    scenario = tmp_path / 'scenario.yaml'
    scenario.write_text(SCENARIO)
    bag = tmp_path / 'bag'
    with Graph() as graph:
        graph.start('mcap_recorder', 'nmpcb_bag.recorder_node', params={'output': str(bag)})
        graph.start('ackermann_sim', 'nmpcb_sim.sim_node',
                    params={'scenario': str(scenario), 'publish_ground_truth_obstacles': True})
        graph.subscribe('sim/ground_truth_moving', MarkerArray)
        graph.subscribe('obstacles', MarkerArray)
        graph.wait_for('odom', Odometry, timeout=20)
        pub = graph.publisher('cmd_vel', TwistStamped)
        # The one command must be in the bag: the sim and the recorder (which looks for new
        # topics every second) both subscribed first.
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(0.5)   # the recorder's subscription matched on its side too
        start = TwistStamped()
        start.twist.linear.x = 0.01   # a command to move starts the run's clock; the car hardly moves
        pub.publish(start)
        status = graph.wait_for('sim/status', String, lambda m: m.data != 'running', timeout=15, since=0.0)
        diagnostics = graph.wait_for('diagnostics', DiagnosticArray, _reports('moving_min_clearance_m'), timeout=5)
        time.sleep(1.0)   # the recorder takes what is left
        walkers = graph.messages('sim/ground_truth_moving', MarkerArray)
        truth = graph.messages('obstacles', MarkerArray)
    assert status.data == 'struck_while_stopped'
    # DELETEALL, then the two walkers by their ids, where each was at the scan.
    assert len(walkers) > 10 and [m.id for m in walkers[-1].markers[1:]] == [0, 1]
    first_y = walkers[0].markers[1].points[0].y
    assert walkers[-1].markers[1].points[0].y < first_y - 1.0
    # In place of perception, the truth has them too, where they are.
    assert len(truth[-1].markers) == 3 and truth[-1].markers[1].points[0].y < first_y - 1.0
    assert float(_value(diagnostics, 'moving_min_clearance_m')) == 0.0
    result = check_run(load_run(bag), vehicle_from_config(config_path('sim_paper')))
    assert result['struck_while_stopped'] and not result['collision'], result['failures']
    assert result['moving_min_clearance_m'] == 0.0 and result['sim_outcome'] == 'struck_while_stopped'


def _value(msg, key):
    return next(kv.value for status in msg.status for kv in status.values if kv.key == key)


def _reports(key):
    """Return a predicate: the diagnostics carry `key` (the sim's, once the run ended)."""
    return lambda msg: any(kv.key == key for status in msg.status for kv in status.values)
