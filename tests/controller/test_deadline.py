"""The controller node's step runner: a result within the deadline, else late, then busy until it ends."""
import threading
import time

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


def test_the_node_commands_a_stop_with_the_steering_held_in_place_of_a_step_past_its_timeout():
    import numpy as np
    import rclpy

    from nmpcb_common.plan import Plan
    from nmpcb_controller.controller_node import ControllerNode
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=47)
    node = None
    try:
        node = ControllerNode(context=context)
        commands, release = [], threading.Event()
        node._publish = lambda speed, yaw_rate, steer, accel: commands.append((time.monotonic(), speed, steer))
        node._commanded_steer = 0.3      # what the car steers with when the step hangs
        node.controller.step = lambda *args, **kwargs: release.wait(2.0)
        node.inputs.state, node.inputs.state_time = np.array([0.0, 0.0, 2.0, 0.0]), node.inputs.now()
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
    finally:
        if node is not None:
            node.finish()
            node.destroy_node()
        rclpy.try_shutdown(context=context)
