"""The controller node's step runner (a result in time, else late, then busy until it ends) and its timer."""
import threading
import time

import numpy as np
import pytest

from nmpcb_controller.deadline import BUSY, DONE, LATE, DeadlineRunner


def test_a_step_past_its_deadline_is_late_then_busy_and_its_result_is_dropped():
    runner = DeadlineRunner('test_step')
    release = threading.Event()
    assert runner.run(0.5, lambda x: 2 * x, 21) == (DONE, 42)
    started = time.monotonic()
    assert runner.run(0.05, release.wait) == (LATE, None)
    assert time.monotonic() - started < 0.5          # the caller waited the deadline, not the step
    assert runner.run(0.05, lambda: 'next') == (BUSY, None)
    release.set()
    runner.settle()
    assert runner.run(0.5, lambda: 'next') == (DONE, 'next')
    runner.close()


def test_a_late_step_that_raised_raises_at_the_next_call():
    runner = DeadlineRunner('test_step')

    def failing():
        time.sleep(0.1)
        raise RuntimeError('solver crashed')
    assert runner.run(0.01, failing) == (LATE, None)
    time.sleep(0.2)
    with pytest.raises(RuntimeError, match='solver crashed'):
        runner.run(0.5, lambda: None)
    runner.close()


@pytest.fixture
def node(ros_domain):
    """Return a controller node in this process on its own context, stepped by hand or by an executor here."""
    import rclpy

    from nmpcb_controller.controller_node import ControllerNode
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    controller = None
    try:
        controller = ControllerNode(context=context)
        yield controller
    finally:
        if controller is not None:
            controller.finish()
            controller.destroy_node()
        rclpy.try_shutdown(context=context)


def test_the_node_commands_a_stop_with_the_steering_held_in_place_of_a_step_past_its_timeout(node):
    from nmpcb_common.plan import Plan
    commands, release = [], threading.Event()
    node._publish = lambda speed, yaw_rate, steer, accel: commands.append((time.monotonic(), speed, steer))
    node._commanded_steer = 0.3      # what the car steers with when the step hangs
    node.controller.step = lambda *args, **kwargs: release.wait(2.0)
    node.inputs.state, node.inputs.state_time = np.array([0.0, 0.0, 2.0, 0.0]), node.inputs.now()
    node.inputs.obstacles_time = node.inputs.now()      # an (empty) obstacle set has just come
    xs = np.arange(0.0, 20.0, 0.5)
    node._plan = Plan.along(np.column_stack([xs, 0 * xs, 0 * xs]), xs, 2.0, t0=node.inputs.now())
    started = time.monotonic()
    node._step()
    node._step()
    # A stop for the late step and one while it runs, each with the steering held.
    assert [(speed, steer) for _, speed, steer in commands] == [(0.0, 0.3), (0.0, 0.3)]
    assert commands[0][0] - started < node.p.step_timeout + 0.05
    assert node.diag.counters['step_late'] == 1 and node.diag.counters['step_busy'] == 1
    release.set()


def test_the_timer_steps_only_when_no_obstacle_set_came_for_obstacles_timeout(node):
    from nmpcb_common.node import NodeExecutor
    steps = []          # every step commands: here a stop, with no odometry
    node._publish = lambda speed, yaw_rate, steer, accel: steps.append(time.monotonic())
    executor = NodeExecutor(context=node.context)
    executor.add_node(node)

    def spin(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
    try:
        spin(1.2)
        # No obstacle sets: the timer steps every obstacles_timeout (0.12 s), inside the driver's 0.2 s.
        assert 5 <= len(steps) <= 11, np.diff(steps)
        # Sets at the control rate step the controller and reset the timer: it adds no step.
        node.create_timer(1.0 / node.p.control_rate, node._on_obstacles)
        steps.clear()
        spin(1.2)
        assert 9 <= len(steps) <= 14, np.diff(steps)
    finally:
        executor.shutdown()
