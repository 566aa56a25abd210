"""Identifying a car's speed response (dead time, lag, odometry scale) from commands and odometry."""
from collections import deque

import numpy as np
import pytest

from nmpcb_common.response import identify, odometry_scale
from nmpcb_sim.perturbations import lagged_accel

MAX_ACCEL = 2.0
PHYSICS_STEP = 0.005
ODOM_PERIOD = 0.02
COMMAND_PERIOD = 0.1


def drive(dead_time: float, time_constant: float, scale: float = 1.0, seconds: float = 30.0, seed: int = 0,
          setpoints=None):
    """Commands (t, v) and odometry (t, v) of a car under a wandering speed setpoint.

    The car is the simulator's: the command acts `dead_time` after it is sent, the speed follows
    it behind `lagged_accel`'s lag, and the odometry reports `scale` times the speed.
    """
    rng = np.random.default_rng(seed)
    if setpoints is None:
        # Holds of 1-3 s at speeds up to 3.5 m/s, with stops and reversing between.
        holds = []
        while sum(h for h, _ in holds) < seconds:
            holds.append((rng.uniform(1.0, 3.0), float(rng.choice([0.0, -0.8, rng.uniform(0.5, 3.5)]))))
        edges = np.cumsum([h for h, _ in holds])
        setpoints = lambda t: holds[min(int(np.searchsorted(edges, t)), len(holds) - 1)][1]  # noqa: E731
    cmds, odom, pending = [], [], deque()
    speed, target = 0.0, 0.0
    for k in range(int(round(seconds / PHYSICS_STEP))):
        t = k * PHYSICS_STEP
        if k % int(round(COMMAND_PERIOD / PHYSICS_STEP)) == 0:
            cmds.append((t, setpoints(t)))
            pending.append((t + dead_time, setpoints(t)))
        while pending and pending[0][0] <= t + 1e-9:
            target = pending.popleft()[1]
        if k % int(round(ODOM_PERIOD / PHYSICS_STEP)) == 0:
            odom.append((t, scale * speed))
        speed += lagged_accel(speed, target, PHYSICS_STEP, time_constant, MAX_ACCEL) * PHYSICS_STEP
    return np.array(cmds), np.array(odom)


def fit(cmds, odom):
    return identify(cmds[:, 0], cmds[:, 1], odom[:, 0], odom[:, 1], MAX_ACCEL)


@pytest.mark.parametrize('dead_time, time_constant', [(0.0, 0.0), (0.05, 0.15), (0.1, 0.3), (0.2, 0.0)])
def test_the_dead_time_and_lag_of_a_car_are_found_from_its_commands_and_odometry(dead_time, time_constant):
    response = fit(*drive(dead_time, time_constant))
    assert response.dead_time == pytest.approx(dead_time, abs=0.011)
    assert response.time_constant == pytest.approx(time_constant, abs=0.021)
    assert response.rms < 0.01


def test_an_odometry_that_reports_too_much_speed_is_measured_and_does_not_bend_the_fit():
    cmds, odom = drive(0.1, 0.3, scale=1.04, seed=1)
    assert odometry_scale(cmds[:, 0], cmds[:, 1], odom[:, 0], odom[:, 1]) == pytest.approx(1.04, abs=0.005)
    response = fit(cmds, odom)
    assert response.odometry_scale == pytest.approx(1.04, abs=0.005)
    assert (response.dead_time, response.time_constant) == pytest.approx((0.1, 0.3), abs=0.021)


def test_a_run_that_ends_against_an_obstacle_still_gives_the_cars_response():
    cmds, odom = drive(0.1, 0.3, seed=2)
    # The last 5 s the car stood (a contact) while the commands went on.
    odom[odom[:, 0] > 25.0, 1] = 0.0
    response = fit(cmds, odom)
    assert (response.dead_time, response.time_constant) == pytest.approx((0.1, 0.3), abs=0.021)


def test_a_steady_speed_tells_nothing_and_gives_no_response():
    cmds, odom = drive(0.1, 0.3, setpoints=lambda t: 1.5)
    assert fit(cmds, odom) is None
    assert identify([], [], odom[:, 0], odom[:, 1], MAX_ACCEL) is None
