"""In the real graph, a walker walks at the car head-on: the car passes (or yields) without contact.

Perception tracks the walker and publishes its velocity on `obstacles/tracks`; the controller
pairs it with the obstacle set by stamp and predicts the walker along its horizon and stops.
"""
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import String

from nmpcb_common.node import LATCHED_QOS
from nmpcb_evaluation.testing import HEAD_ON_WALKER, TEST_CONTROLLER_PARAMS, Graph


def _controller_value(msg: DiagnosticArray, key: str):
    return next((kv.value for status in msg.status if 'mpc_controller' in status.name
                 for kv in status.values if kv.key == key), None)


@pytest.mark.slow
def test_a_head_on_walker_in_the_graph_makes_the_car_pass_without_contact(tmp_path):
    scenario = tmp_path / 'head_on_walker.yaml'
    scenario.write_text(HEAD_ON_WALKER)
    with Graph(log_dir=tmp_path) as graph:
        graph.subscribe('diagnostics', DiagnosticArray)
        graph.start('ackermann_sim', 'nmpcb_sim.sim_node', params={'scenario': str(scenario)})
        graph.start('scan_to_polygons', 'nmpcb_perception.perception_node')
        graph.start('neural_dubins_planner', 'nmpcb_planner.neural_dubins_node')
        graph.start('mpc_controller', 'nmpcb_controller.controller_node', params=TEST_CONTROLLER_PARAMS)
        status = graph.wait_for('sim/status', String, lambda m: m.data != 'running', timeout=120,
                                qos=LATCHED_QOS)
        diagnostics = graph.messages('diagnostics', DiagnosticArray)
    assert status.data == 'goal_reached'      # a contact would have ended it: collision or struck_while_stopped
    steps = [int(v) for v in (_controller_value(m, 'steps') for m in diagnostics) if v is not None]
    missing = [int(v) for v in (_controller_value(m, 'tracks_missing') for m in diagnostics) if v is not None]
    # The tracks reached the controller with their obstacle sets: nearly every step had them.
    assert steps and (missing[-1] if missing else 0) < 0.2 * steps[-1]
