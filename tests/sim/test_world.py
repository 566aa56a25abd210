import numpy as np
import pytest

from nmpcb_common.geometry import ConvexPolygon
from nmpcb_common.scenario import Scenario
from nmpcb_common.vehicle import CommandRejected, VehicleParams
from nmpcb_sim.world import Outcome, SimParams, Simulator

CAR = VehicleParams()


def open_field(obstacles=(), goal=(100.0, 0.0, 0.0), time_limit=60.0):
    return Scenario('test', start=np.zeros(3), goal=np.array(goal), obstacles=list(obstacles),
                    bounds=np.array([-200, -200, 200, 200]), time_limit=time_limit)


def drive(sim, speed, yaw_rate, duration, period=0.1):
    for _ in range(int(round(duration / period))):
        sim.command(speed, yaw_rate)
        sim.step(period)


def test_speed_is_tracked_within_the_acceleration_limit():
    sim = Simulator(open_field(), CAR)
    drive(sim, 3.0, 0.0, 1.0)
    assert sim.state[2] == pytest.approx(CAR.max_accel * 1.0, abs=0.02)
    drive(sim, 3.0, 0.0, 2.0)
    assert sim.state[2] == pytest.approx(3.0, abs=1e-6)


def test_constant_yaw_rate_command_drives_the_closed_form_circle():
    sim = Simulator(open_field(), CAR, SimParams(max_steer_rate=100.0))
    sim.state[2] = 2.0
    yaw_rate = 2.0 * np.tan(0.3) / CAR.wheelbase
    drive(sim, 2.0, yaw_rate, 4.0)
    radius = CAR.wheelbase / np.tan(0.3)
    phi = 2.0 * 4.0 / radius
    assert sim.steer == pytest.approx(0.3, abs=1e-6)
    assert np.allclose(sim.state[:2], [radius * np.sin(phi), radius * (1 - np.cos(phi))], atol=0.05)


def test_watchdog_brakes_to_a_stop_without_fresh_commands():
    sim = Simulator(open_field(), CAR)
    drive(sim, 3.0, 0.0, 3.0)   # the last command came 0.1 s ago
    sim.step(0.09)
    assert sim.state[2] == pytest.approx(3.0)
    assert not sim.braking
    sim.step(0.02 + 3.0 / CAR.max_accel)
    assert sim.state[2] == pytest.approx(0.0, abs=1e-9)
    assert sim.watchdog_stops == 1


def test_the_run_clock_starts_at_the_first_command_to_move():
    scenario = open_field()
    sim = Simulator(scenario, CAR)
    for _ in range(30):
        sim.command(0.0, 0.0)
        sim.step(0.1)
    assert sim.run_time == 0.0 and sim.outcome is Outcome.RUNNING
    sim.command(1.0, 0.0)
    sim.step(0.5)
    assert sim.run_time == pytest.approx(0.5)


def test_a_car_never_told_to_move_times_out_the_limit_after_the_first_command():
    scenario = open_field()
    sim = Simulator(scenario, CAR)
    sim.step(5.0)                      # no command yet: the stack is starting
    sim.command(0.0, 0.0)
    sim.step(scenario.time_limit - 0.1)
    assert sim.outcome is Outcome.RUNNING
    sim.step(0.2)
    assert sim.outcome is Outcome.TIMEOUT


def test_the_watchdog_counts_no_stop_of_a_car_told_to_stand():
    sim = Simulator(open_field(), CAR)
    sim.command(0.0, 0.0)
    sim.step(1.0)
    assert sim.braking and sim.watchdog_stops == 0
    sim.command(1.0, 0.0)
    sim.step(1.0)
    assert sim.watchdog_stops == 1


@pytest.mark.parametrize('speed, yaw_rate', [(np.nan, 0.0), (1.0, np.inf), (9.0, 0.0), (-3.0, 0.0)])
def test_bad_commands_are_rejected_and_the_car_brakes(speed, yaw_rate):
    sim = Simulator(open_field(), CAR)
    drive(sim, 2.0, 0.0, 2.0)
    with pytest.raises(CommandRejected):
        sim.command(speed, yaw_rate)
    sim.step(0.1)
    assert sim.state[2] < 2.0 - 0.9 * CAR.max_accel * 0.1
    assert sim.rejected_commands == 1


def test_collision_of_the_true_footprint_stops_the_car():
    # The rear-axle point passes 1.0 m beside the box, but the 1.6 m wide body hits it.
    box = ConvexPolygon([[10, 0.5], [12, 0.5], [12, 3], [10, 3]])
    sim = Simulator(open_field([box]), CAR)
    for _ in range(100):
        sim.command(3.0, 0.0)
        if sim.step(0.1) is not Outcome.RUNNING:
            break
    assert sim.outcome is Outcome.COLLISION
    assert sim.state[2] == 0.0
    x_at_stop = sim.state[0]
    sim.command(3.0, 0.0)
    sim.step(1.0)
    assert sim.state[0] == x_at_stop
    front = x_at_stop + CAR.length - CAR.rear_overhang
    assert front == pytest.approx(10.0, abs=3.0 * 0.005 + 1e-6)


def test_goal_timeout_and_bounds():
    sim = Simulator(open_field(goal=(5.0, 0.0, 0.0)), CAR)
    drive(sim, 2.0, 0.0, 6.0)
    assert sim.outcome is Outcome.GOAL_REACHED
    sim = Simulator(open_field(time_limit=1.0), CAR)
    drive(sim, 1.0, 0.0, 1.5)
    assert sim.outcome is Outcome.TIMEOUT
    scenario = open_field()
    scenario.bounds = np.array([-1, -1, 3, 1])
    sim = Simulator(scenario, CAR)
    drive(sim, 2.0, 0.0, 3.0)
    assert sim.outcome is Outcome.OUT_OF_BOUNDS


def test_a_goal_given_up_ends_the_run_once_the_car_stands_and_not_while_it_is_taken_up_again():
    sim = Simulator(open_field(), CAR)
    drive(sim, 2.0, 0.0, 2.0)
    sim.give_up()
    assert sim.outcome is Outcome.RUNNING                        # still braking: its stop is judged too
    sim.give_up(False)                                           # a way opened again
    drive(sim, 0.0, 0.0, 2.0)
    assert sim.outcome is Outcome.RUNNING and sim.state[2] == 0.0
    sim.give_up()
    assert sim.outcome is Outcome.GOAL_UNREACHABLE
