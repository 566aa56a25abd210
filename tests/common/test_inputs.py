"""PlanningInputs takes odometry when a step asks: the latest state, its receipt time, jumps, remapping."""
import time

import pytest
import rclpy
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from nmpcb_common.inputs import PlanningInputs
from nmpcb_common.node import Diagnostics


@pytest.fixture
def context(ros_domain):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


def _odom(x: float) -> Odometry:
    odom = Odometry()
    odom.header.frame_id = 'odom'
    odom.pose.pose.position.x = x
    odom.pose.pose.orientation.w = 1.0
    return odom


def _take_until(inputs: PlanningInputs, x: float, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        inputs.take_odometry()
        if inputs.state is not None and inputs.state[0] == x:
            return
        time.sleep(0.01)
    raise AssertionError(f'odometry at x={x} never taken; state {inputs.state}')


@pytest.mark.parametrize('remap', [False, True])
def test_the_latest_odometry_is_taken_with_its_receipt_time_and_jumps_are_counted(context, remap):
    args = ['--ros-args', '-r', 'odom:=car/odom'] if remap else None
    owner = Node('inputs_owner', context=context, cli_args=args)
    driver = Node('driver', context=context)
    inputs = PlanningInputs(owner, Diagnostics(owner), 'odom', max_speed=2.0, jump_tolerance=1.0)
    try:
        inputs.subscribe(goal=False)
        pub = driver.create_publisher(Odometry, '/car/odom' if remap else '/odom',
                                      QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        deadline = time.monotonic() + 5.0
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        for x in (0.0, 0.01, 0.02):
            pub.publish(_odom(x))
        _take_until(inputs, 0.02)
        published = inputs.now()
        assert 0.0 <= inputs.odom_age() < 1.0 and inputs.state_time <= published
        assert 'odom_jumps' not in inputs._diag.counters and not inputs.jumped
        pub.publish(_odom(5.0))           # 5 m in well under a second: farther than the car can drive
        _take_until(inputs, 5.0)
        assert inputs.jumped and inputs._diag.counters['odom_jumps'] == 1
        # Taken late, a message is as old as its receipt, not as its taking.
        pub.publish(_odom(5.01))
        time.sleep(0.3)
        _take_until(inputs, 5.01)
        assert inputs.odom_age() >= 0.25
    finally:
        inputs.destroy()
        owner.destroy_node()
        driver.destroy_node()
