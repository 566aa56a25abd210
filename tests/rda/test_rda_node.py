"""The rda_planner node: a plan the controller accepts, and publishing through failures."""
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry, Path
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import serialize_message

from nmpcb_common.cdr import decode_path
from nmpcb_common.plan import Plan
from nmpcb_evaluation.testing import Graph


def _status(array, name):
    return next((s for s in array.status if s.hardware_id == name), None)


def _value(status, key):
    return next((kv.value for kv in status.values if kv.key == key), None)


def test_the_controller_drives_on_the_rda_plan_without_falling_back():
    with Graph() as g:
        g.start('ackermann_sim', 'nmpcb_sim.sim_node',
                params={'scenario': 'default', 'publish_ground_truth_obstacles': True})
        g.start('rda_planner', 'nmpcb_planner.rda_node')
        plan = g.wait_for('plan', Path, lambda m: len(m.poses) > 11, timeout=30)
        assert plan.header.frame_id == 'odom'
        _, times, poses = decode_path(serialize_message(plan))
        assert Plan.of_timed_poses(times, poses) is not None, 'the controller would reject this plan'
        g.start('mpc_controller', 'nmpcb_controller.controller_node')
        g.wait_for('cmd_vel', TwistStamped, lambda m: m.twist.linear.x > 0.3, timeout=40)
        g.wait_for('odom', Odometry, lambda m: m.twist.twist.linear.x > 0.3, timeout=10)
        rda = g.wait_for('diagnostics', DiagnosticArray,
                         lambda m: _status(m, 'rda_planner') is not None
                         and int(_value(_status(m, 'rda_planner'), 'plans') or 0) > 5, timeout=20)
        assert _value(_status(rda, 'rda_planner'), 'failures') is None
        assert _value(_status(rda, 'rda_planner'), 'reference') == 'global'
        ctrl = g.wait_for('diagnostics', DiagnosticArray,
                          lambda m: _status(m, 'mpc_controller') is not None
                          and int(_value(_status(m, 'mpc_controller'), 'steps') or 0) > 5, timeout=20)
        # A late solve (the machine is shared) says nothing about the plan; any other reason would.
        keys = [kv.key for kv in _status(ctrl, 'mpc_controller').values]
        assert not [k for k in keys if k.startswith('fallback_') and k not in ('fallback_late', 'fallback_brake')], keys


@pytest.fixture
def node(ros_domain):
    """Return a node in this process on its own context, its timer driven by hand."""
    from rclpy.parameter import Parameter

    from nmpcb_planner.rda_node import RdaNode
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    rda = None
    try:
        rda = RdaNode(context=context, parameter_overrides=[Parameter('goal', value=[40.0, 0.0, 0.0])])
        yield rda, context
    finally:
        if rda is not None:
            rda.destroy_node()
        rclpy.try_shutdown(context=context)


def test_the_node_keeps_publishing_the_last_good_plan_through_failures(node):
    rda, context = node
    received = []
    rda.create_subscription(Path, 'plan', received.append, 50)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(rda)
    odom = Odometry()
    odom.pose.pose.orientation.w = 1.0
    odom.twist.twist.linear.x = 1.0
    rda.inputs.on_odom(serialize_message(odom))
    rda._on_timer()
    rda.planner.force_failure = True
    for _ in range(3):
        rda.inputs.on_odom(serialize_message(odom))
        rda._on_timer()
    for _ in range(20):
        executor.spin_once(timeout_sec=0.05)
    executor.shutdown()
    # The node's own timer may add plans while spinning; each is another failed solve.
    assert len(received) >= 4
    first = [(p.header.stamp.sec, p.header.stamp.nanosec, p.pose.position.x) for p in received[0].poses]
    for later in received[1:]:
        assert [(p.header.stamp.sec, p.header.stamp.nanosec, p.pose.position.x) for p in later.poses] == first
    assert rda.diag.counters['failures'] == rda.diag.counters['status_failed'] >= 3
