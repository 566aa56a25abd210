"""A car slower than cmd_vel's contract: a dead time and a speed lag the controller is told of.

Every model the controller checks with (the stop, the last command, the state prediction, the
setpoint) is compared with the simulator's car (`lagged_accel`, `bicycle_step`), which the
perturbations drive; and a closed loop shows what being told changes.
"""
import math

import numpy as np
import pytest

from nmpcb_common.geometry import ConvexPolygon
from nmpcb_common.scenario import Scenario
from nmpcb_common.vehicle import SETTLED, VehicleParams, bicycle_step, stopping_distance, stopping_time
from nmpcb_controller.controller import (
    MpcController,
    arc_times,
    last_command_stop,
    predict_state,
    stopping_arc,
)
from nmpcb_controller.ocp import MpcParams
from nmpcb_evaluation.closed_loop import run_closed_loop
from nmpcb_planner.planner import NeuralDubinsPlanner, PlannerParams
from nmpcb_planner.recovery import RecoveryParams
from nmpcb_sim.perturbations import PerturbationParams, lagged_accel

VEHICLE = VehicleParams()
LAG = 0.3
H = 1e-4


def simulated(state, targets, steer, until):
    """Return the times, states (x, y, v, theta) and travel of the simulator's car under `targets(t)`, every H."""
    state = np.asarray(state, dtype=float).copy()
    times, states, travel = [0.0], [state.copy()], [0.0]
    t = 0.0
    while not until(t, state):
        accel = lagged_accel(state[2], targets(t), H, LAG, VEHICLE.max_accel)
        before = state[:2].copy()
        state = bicycle_step(state, accel, steer, H, VEHICLE.wheelbase)
        t += H
        times.append(t)
        states.append(state.copy())
        travel.append(travel[-1] + np.hypot(*(state[:2] - before)))
    return np.array(times), np.array(states), np.array(travel)


@pytest.mark.parametrize('speed', [3.2, 0.4])
def test_a_stop_behind_a_speed_lag_is_the_simulated_cars_stop(speed):
    """From 3.2 m/s the car brakes at the limit, then behind the lag; from 0.4 m/s behind the lag alone."""
    state = np.array([1.0, -2.0, speed, 0.4])
    steer = 0.3
    arc = stopping_arc(VEHICLE, state, steer, 0.05, LAG)
    times, states, travel = simulated(state, lambda t: 0.0, steer, lambda t, s: s[2] < 1e-4 * speed)
    assert travel[-1] == pytest.approx(stopping_distance(speed, VEHICLE.max_accel, LAG), abs=2e-3)
    assert np.allclose(arc[-1, [0, 1, 3]], states[-1, [0, 1, 3]], atol=3e-3)
    # Along the way: the speed at each pose's travel, and when the car is there.
    arc_travel = np.linspace(0, travel[-1], len(arc) + 1)[1:]
    assert np.allclose(arc[:, 2], np.interp(arc_travel, travel, states[:, 2]), atol=0.01)
    settled = arc[:, 2] >= 2 * SETTLED * min(speed, LAG * VEHICLE.max_accel)
    assert np.allclose(arc_times(VEHICLE, speed, arc, LAG)[settled],
                       np.interp(arc_travel[settled], travel, times), atol=0.01)
    assert stopping_time(speed, VEHICLE.max_accel, LAG) > stopping_time(speed, VEHICLE.max_accel)
    assert stopping_distance(speed, VEHICLE.max_accel, 0.0) == pytest.approx(speed ** 2 / (2 * VEHICLE.max_accel))


@pytest.mark.parametrize('setpoint', [3.0, 2.2, 0.5])
def test_a_last_command_behind_a_lag_is_held_then_braked_as_by_the_simulated_car(setpoint):
    """Held for the watchdog's 0.2 s (at the limit, then behind the lag), then braked to standstill."""
    state = np.array([0.0, 0.0, 2.0, 0.0])
    hold, steer = 0.2, 0.1
    poses, times = last_command_stop(VEHICLE, state, setpoint, steer, hold, 0.05, LAG)
    _, states, _ = simulated(state, lambda t: setpoint if t < hold - H / 2 else 0.0, steer,
                             lambda t, s: t > hold and s[2] < 1e-4)
    assert np.allclose(poses[-1, [0, 1, 3]], states[-1, [0, 1, 3]], atol=3e-3)
    held = times <= hold + 1e-9
    sim_at = np.round(times[held] / H).astype(int)
    assert np.allclose(poses[held, 2], states[sim_at, 2], atol=2e-3)
    assert np.all(np.diff(times) >= 0)


def test_the_state_is_predicted_over_the_commands_in_flight_behind_the_lag():
    state = np.array([0.0, 0.0, 2.0, 0.0])
    commands = [(-0.05, 1.0, 0.0), (0.05, 2.5, 0.0)]
    predicted = predict_state(VEHICLE, state, 0.0, 0.3, commands, lag=LAG)
    _, states, _ = simulated(state, lambda t: 1.0 if t < 0.05 else 2.5, 0.0, lambda t, s: t >= 0.3 - H / 2)
    assert predicted == pytest.approx(states[-1], abs=2e-3)
    assert predicted[2] != pytest.approx(predict_state(VEHICLE, state, 0.0, 0.3, commands)[2], abs=0.05)


def test_setpoints_lead_a_lagging_car_to_the_planned_speed_and_never_across_standstill():
    dt = MpcParams().dt
    told = MpcController(MpcParams(speed_time_constant=LAG), VEHICLE)
    untold = MpcController(MpcParams(), VEHICLE)
    for speed, accel in [(2.0, -1.0), (1.0, 1.5), (3.0, -0.5)]:
        state = np.array([0.0, 0.0, speed, 0.0])
        setpoint, _ = told._setpoint(np.array([accel, 0.0]), state)
        _, states, _ = simulated(state, lambda t: setpoint, 0.0, lambda t, s: t >= dt - H / 2)
        assert states[-1, 2] == pytest.approx(speed + accel * dt, abs=0.01)
        assert untold._setpoint(np.array([accel, 0.0]), state)[0] == pytest.approx(speed + accel * dt)
    # The plan stops the car: the setpoint is standstill, not a reverse speed.
    assert told._setpoint(np.array([-1.0, 0.0]), np.array([0.0, 0.0, 0.1, 0.0]))[0] == 0.0
    assert told._setpoint(np.array([1.0, 0.0]), np.array([0.0, 0.0, -0.1, 0.0]))[0] == 0.0


def test_a_command_takes_effect_after_the_dead_time():
    assert MpcController(MpcParams(actuator_dead_time=0.1), VEHICLE).takes_effect(5.0) == pytest.approx(5.1)
    assert MpcController(MpcParams(), VEHICLE).takes_effect(5.0) == 5.0
    with pytest.raises(ValueError):
        MpcParams(speed_time_constant=-0.1)


# A corridor 8 m wide, closed 12 m ahead: too narrow to turn in, so the car must stop before the end.
DEAD_END = Scenario(name='dead_end', start=np.array([0.0, 0.0, 0.0]), goal=np.array([30.0, 0.0, 0.0]),
                    obstacles=[ConvexPolygon.rectangle(12.0, 0.0, 1.0, 10.0),
                               ConvexPolygon.rectangle(6.0, 4.5, 22.0, 1.0),
                               ConvexPolygon.rectangle(6.0, -4.5, 22.0, 1.0)],
                    bounds=np.array([-10.0, -15.0, 40.0, 15.0]), time_limit=10.0)


def test_told_of_its_lag_the_controller_stops_a_lagging_car_with_its_margin_and_untold_it_does_not():
    """The harsh profile's car (0.1 s dead time, 0.3 s lag) drives at 3 m/s into a dead end.

    Untold, the car decelerates less than planned and its certified stops run out (no_clear_stop);
    told, the plans hold: no fallback, and it stands its margin from the wall.
    """
    car = PerturbationParams(command_latency=0.1, speed_time_constant=LAG)
    records = {}
    for told in (False, True):
        params = MpcParams(solver='ipopt', deadline=5.0, actuator_dead_time=0.1 if told else 0.0,
                           speed_time_constant=LAG if told else 0.0)
        planner = NeuralDubinsPlanner(PlannerParams(recovery=RecoveryParams(enabled=False)), VEHICLE,
                                      use_network=False)
        records[told] = run_closed_loop(DEAD_END, VEHICLE, MpcController(params, VEHICLE), planner,
                                        perturbation=car)
    margin = MpcParams().clearance_margin
    assert records[True].min_clearance >= margin and not records[True].fallbacks
    assert records[True].trajectory[:, 2].max() > 2.5 and math.isclose(records[True].trajectory[-1, 2], 0.0,
                                                                      abs_tol=1e-3)
    assert records[False].min_clearance < margin and records[False].fallbacks.get('no_clear_stop', 0) > 0
