"""The controller core: the dual distance, one safe solve, fallbacks, limits, a closed loop."""
import os

import casadi as ca
import numpy as np
import pytest

from nmpcb_bringup.procstat import resident_mb
from nmpcb_common.geometry import Circle, ConvexPolygon, clearance
from nmpcb_common.obstacles import PackedPolygons
from nmpcb_common.scenario import Scenario
from nmpcb_common.vehicle import VehicleParams, bicycle_step
from nmpcb_controller.controller import (
    MpcController,
    clear_of,
    footprint_corners,
    last_command_stop,
    predict_state,
    rollout,
    stopping_arc,
)
from nmpcb_controller.formulations.block import Cover
from nmpcb_controller.ocp import MpcParams
from nmpcb_evaluation.closed_loop import run_closed_loop
from nmpcb_planner.planner import NeuralDubinsPlanner, PlannerParams
from nmpcb_planner.recovery import RecoveryParams
from nmpcb_sim.generators import generate_line

VEHICLE = VehicleParams()
N = MpcParams().horizon


def dubins_baseline():
    """Make the obstacle-unaware Dubins reference, as the dubins_planner node plans it."""
    return NeuralDubinsPlanner(PlannerParams(recovery=RecoveryParams(enabled=False)), VEHICLE, use_network=False)


def _straight_reference(x0=0.0, speed=3.0, dt=0.1):
    s = x0 + speed * dt * np.arange(1, N + 2)
    return np.column_stack([s, np.zeros(N + 1), np.full(N + 1, speed), np.zeros(N + 1)])


@pytest.mark.parametrize('point', [[4.0, 0.3], [-3.0, 5.0], [2.5, 2.5], [0.0, -6.0]])
def test_dual_of_the_point_distance_equals_the_true_distance(point):
    """Eq. (13): max (A p - b)^T lam s.t. ||A^T lam|| <= 1, lam >= 0 is the distance to the polygon."""
    poly = ConvexPolygon(np.array([[0.0, -1.0], [2.0, 0.0], [1.0, 2.0], [-1.0, 1.0]]))
    lam = ca.MX.sym('lam', len(poly.b))
    value = ca.mtimes((poly.A @ np.asarray(point) - poly.b)[None, :], lam)
    solver = ca.nlpsol('dual', 'ipopt', {'x': lam, 'f': -value, 'g': ca.sumsqr(ca.mtimes(poly.A.T, lam))},
                       {'print_time': False, 'ipopt': {'print_level': 0, 'sb': 'yes', 'tol': 1e-10}})
    result = solver(x0=np.full(len(poly.b), 0.1), lbx=0, ubx=np.inf, lbg=-np.inf, ubg=1.0)
    assert -float(result['f']) == pytest.approx(float(poly.signed_distance(point)[0]), abs=1e-6)


def test_packed_distances_match_each_polygon():
    rng = np.random.default_rng(0)
    polys = [ConvexPolygon.from_points(rng.uniform(-3, 3, (6, 2)) + rng.uniform(-10, 10, 2)) for _ in range(4)]
    polys.append(Circle([1.0, 2.0], 1.5).as_polygon(8))
    points = rng.uniform(-12, 12, (40, 2))
    expected = np.array([p.signed_distance(points) for p in polys])
    assert np.allclose(PackedPolygons(polys).signed_distance(points), expected, atol=1e-12)


def test_packed_contact_test_agrees_with_the_exact_clearance():
    rng = np.random.default_rng(1)
    polys = [ConvexPolygon.from_points(rng.uniform(-2, 2, (int(rng.integers(3, 9)), 2)) + rng.uniform(-6, 6, 2))
             for _ in range(5)]
    states = np.column_stack([rng.uniform(-8, 8, (300, 2)), np.zeros(300), rng.uniform(-np.pi, np.pi, 300)])
    touching = PackedPolygons(polys).touches(footprint_corners(VEHICLE, states), np.arange(5), margin=0.2)
    exact = np.array([[clearance(VEHICLE.footprint(x, y, th), [p]) for x, y, _, th in states] for p in polys])
    assert np.all(touching[exact <= 0.2])                  # never misses a pose within the margin
    assert not np.any(touching[exact > 0.2 * np.sqrt(2) + 1e-9])  # and is tight up to a corner-to-corner gap


def test_disc_cover_contains_the_true_rectangle():
    for discs in (1, 2, 3):
        cover = Cover.of(VEHICLE, discs)
        state = np.array([3.0, -2.0, 0.0, 0.7])
        corners = VEHICLE.footprint(*state[[0, 1, 3]]).vertices
        centres = cover.centres(state)
        gaps = np.linalg.norm(corners[:, None, :] - centres[None], axis=2).min(axis=1)
        assert np.all(gaps <= cover.radius + 1e-9)


def test_the_capsule_cover_contains_the_rectangle_and_stands_out_of_it_by_the_tolerance():
    state = np.array([3.0, -2.0, 0.0, 0.7])
    rectangle = VEHICLE.footprint(*state[[0, 1, 3]])
    for tolerance in (0.05, 0.1, 0.3):
        cover = Cover.capsule(VEHICLE, tolerance)
        assert cover.radius == pytest.approx(VEHICLE.width / 2 + tolerance)
        a, b = cover.centres(state)
        # Every point of the rectangle (its boundary, densely) lies within the radius of segment ab.
        edge = rectangle.vertices
        points = np.vstack([edge[i] + np.linspace(0, 1, 50)[:, None] * (edge[(i + 1) % 4] - edge[i]) for i in range(4)])
        along = np.clip((points - a) @ (b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        nearest = a + along[:, None] * (b - a)
        assert np.max(np.linalg.norm(points - nearest, axis=1)) <= cover.radius + 1e-9
        # Across the car it is only the tolerance wider than the car.
        mid = (a + b) / 2
        side = np.array([-np.sin(state[3]), np.cos(state[3])])
        assert rectangle.signed_distance(mid + side * (cover.radius + 1e-6))[0] == pytest.approx(tolerance, abs=1e-5)


@pytest.mark.parametrize('formulation', ['mdd1', 'mdd2', 'mpc_dcbf'])
def test_one_solve_keeps_the_footprint_the_margin_off_a_polygon_across_the_reference(formulation):
    params = MpcParams(formulation=formulation, solver='ipopt', deadline=1.0)   # a cold start
    controller = MpcController(params, VEHICLE)
    # Across the path, within the horizon's reach yet far enough to stop before at full braking.
    wall = ConvexPolygon.rectangle(8.0, 0.0, 1.0, 6.0)
    out = controller.step(np.array([0.0, 0.0, 3.0, 0.0]), _straight_reference(), [wall], now=0.0)
    assert not out.fallback, out.reason
    assert out.obstacles == 1
    for x, y, _, theta in out.horizon[1:params.cbf_horizon + 1]:
        gap = clearance(VEHICLE.footprint(x, y, theta), [wall])
        assert gap >= params.clearance_margin - 1e-3
    free = MpcController(params, VEHICLE).step(np.array([0.0, 0.0, 3.0, 0.0]), _straight_reference(), [], now=0.0)
    assert out.horizon[-1, 2] < free.horizon[-1, 2] - 0.05     # the DCBF decay makes it slow down


@pytest.mark.parametrize('formulation', ['mdd1', 'mdd2'])
@pytest.mark.parametrize('gap', [0.05, 0.2, 0.35])
def test_a_car_standing_beside_an_obstacle_within_its_margins_drives_on_keeping_its_gap(formulation, gap):
    # Beside the middle of the car: its capsule's ends are far from it, its axis is not. The
    # DCBF must decay from the distance the constraint bounds, and inside a margin the plan
    # and its stops keep the gap there is (else no solve is feasible, or none is used).
    controller = MpcController(MpcParams(formulation=formulation, solver='ipopt', deadline=1.0), VEHICLE)
    rock = Circle([1.5, VEHICLE.width / 2 + gap + 0.5], 0.5)
    out = controller.step(np.zeros(4), _straight_reference(speed=1.0), [rock], now=0.0)
    assert not out.fallback, out.reason
    gaps = [clearance(VEHICLE.footprint(x, y, theta), [rock]) for x, y, _, theta in out.horizon]
    assert min(gaps) >= gap - 1e-3
    assert out.horizon[-1, 0] > 0.5 and out.accel > 0


def test_with_more_obstacles_than_slots_the_one_the_plan_drives_towards_enters():
    params = MpcParams(solver='ipopt', deadline=1.0, max_obstacles=1)
    controller = MpcController(params, VEHICLE)
    wall = ConvexPolygon.rectangle(8.0, 0.0, 1.0, 6.0)
    # Nearer to the car than the wall, but beside and behind it: the horizon moves away from it.
    beside = ConvexPolygon.rectangle(-2.0, 3.0, 1.0, 1.0)
    state = np.array([0.0, 0.0, 3.0, 0.0])
    gaps = [clearance(VEHICLE.footprint(0.0, 0.0, 0.0), [o]) for o in (beside, wall)]
    assert gaps[0] < gaps[1]
    out = controller.step(state, _straight_reference(), [beside, wall], now=0.0, ids=['beside', 'wall'])
    assert not out.fallback, out.reason
    assert out.obstacles == 1 and controller._slot_ids == ['wall']
    for x, y, _, theta in out.horizon[1:params.cbf_horizon + 1]:
        assert clearance(VEHICLE.footprint(x, y, theta), [wall]) >= params.clearance_margin - 1e-3


def test_forced_solver_failure_falls_back_to_the_plan_then_brakes():
    params = MpcParams(solver='ipopt', fallback_steps=2)
    controller = MpcController(params, VEHICLE)
    state = np.array([0.0, 0.0, 2.0, 0.0])
    good = controller.step(state, _straight_reference(speed=2.0), [], now=0.0)
    assert not good.fallback

    def broken(*args, **kwargs):
        raise RuntimeError('injected failure')
    for problem in controller.problems:
        problem.solve = broken
    first = controller.step(state, _straight_reference(speed=2.0), [], now=0.1)
    assert first.fallback and first.reason == 'solver_exception'
    assert first.accel == pytest.approx(good.horizon is not None and controller._last.inputs[1][0])
    second = controller.step(state, _straight_reference(speed=2.0), [], now=0.2)
    assert second.fallback and controller.fallbacks['brake'] == 0
    third = controller.step(state, _straight_reference(speed=2.0), [], now=0.3)
    assert third.fallback and controller.fallbacks['brake'] == 1
    # Standstill is the setpoint: the driver brakes at its limit even if no command follows.
    assert third.accel == -VEHICLE.max_accel and third.speed == 0.0
    assert controller.fallbacks['solver_exception'] == 3


ROCK_ON_THE_LINE = Scenario(name='rock_on_the_line', start=np.array([0.0, 0.0, 0.0]),
                            goal=np.array([36.0, 0.0, 0.0]), obstacles=[Circle([14.0, 1.0], 1.5)],
                            bounds=np.array([-10.0, -20.0, 50.0, 20.0]), time_limit=40.0)


@pytest.mark.parametrize('first_late_step', [22, 25, 28, 31])
def test_late_solves_on_a_loaded_computer_never_end_in_contact(first_late_step):
    """The collision under load, made deterministic.

    The command acts 0.09 s after the state was measured, and 12 solves in a row miss their
    deadline while the car swerves round a rock on its (obstacle-unaware) reference. Before the
    fix, from step 28 on, the car followed the shifted plan, then braked with a steering nobody
    had checked, computed for a state it had already left, and hit the rock.
    """
    controller = MpcController(MpcParams(solver='ipopt', deadline=5.0), VEHICLE)
    record = run_closed_loop(ROCK_ON_THE_LINE, VEHICLE, controller, dubins_baseline(), command_delay=0.09,
                             deadline_trips=range(first_late_step, first_late_step + 12))
    assert record.min_clearance > 0.0
    assert record.outcome == 'goal_reached'
    assert record.fallbacks['late'] == 12 and 'no_clear_stop' not in record.fallbacks


# Steps whose solve missed its deadline in a loaded bench run (`nmpcb bench controller`, MPC-DCBF
# with the tuned IPOPT, line seed 15) that ended in a collision.
LOADED_BENCH_LATE_STEPS = [0, 1, 16, 21, 144, 173, 178, 179, 180, 181, 182, 183, 227, 250, 251, 252, 253, 254,
                           255, 256, 257, 258, 259, 260, 261, 262]


def test_once_braking_the_car_keeps_braking_with_its_steering_until_a_solve_is_used():
    """A braking command carries no steering (standstill as the speed), so the car keeps its own.

    And a plan's later inputs assume the car followed its earlier ones. The controller used to
    resume the plan after braking and to brake with another steering than the car's: in this
    run, made deterministic from a loaded bench run, it re-accelerated into a turn its
    rate-limited steering could not follow, and hit an obstacle at 26.3 s. That run was MPC-DCBF;
    on this scenario MPC-DCBF with IPOPT no longer leaves the start (every solve from standstill
    hits the iteration limit), so the run is MDD-I's, with the same late steps.
    """
    controller = MpcController(MpcParams(formulation='mdd1', solver='ipopt', deadline=5.0), VEHICLE)
    outputs = []
    step = controller.step

    def recording(*args, **kwargs):
        outputs.append(step(*args, **kwargs))
        return outputs[-1]
    controller.step = recording
    record = run_closed_loop(generate_line(15), VEHICLE, controller, dubins_baseline(),
                             deadline_trips=LOADED_BENCH_LATE_STEPS)
    assert np.abs(record.trajectory[:, 2]).max() > 1.0          # it drove, and braked from speed
    assert record.min_clearance > controller.params.stop_margin
    assert 'no_clear_stop' not in record.fallbacks
    braking = [(before, out) for before, out in zip(outputs, outputs[1:])
               if out.fallback and before.fallback and before.speed == 0.0]
    assert braking
    assert all(out.speed == 0.0 and out.accel <= 0.0 and out.steer == before.steer for before, out in braking)


def test_a_last_command_is_held_for_the_watchdog_then_the_car_brakes_with_its_steering():
    state = np.array([1.0, 2.0, 3.0, 0.5])
    assert np.allclose(last_command_stop(VEHICLE, state, 3.0, 0.2, 0.0, 0.1)[0],
                       stopping_arc(VEHICLE, state, 0.2, 0.1))
    straight, times = last_command_stop(VEHICLE, state, 3.0, 0.0, 0.2, 0.1)
    travel = np.hypot(*(straight[-1, :2] - state[:2]))
    assert travel == pytest.approx(3.0 * 0.2 + 3.0 ** 2 / (2 * VEHICLE.max_accel), abs=1e-6)
    assert straight[-1, 2] == pytest.approx(0.0)
    # Each pose's time: the hold, then braking at the limit to standstill.
    assert np.all(np.diff(times) >= 0)
    assert times[-1] == pytest.approx(0.2 + 3.0 / VEHICLE.max_accel)
    # Speeding up towards the setpoint within the acceleration limit during the hold.
    faster = last_command_stop(VEHICLE, state, 3.5, 0.0, 0.2, 0.1)[0]
    assert np.hypot(*(faster[-1, :2] - state[:2])) > travel


def test_a_controller_that_dies_at_any_step_leaves_the_car_to_stop_clear():
    """The driver's watchdog brakes the car 0.2 s after the last command.

    Whenever that last command came (here during the approach to and the pass of the rock), the
    car stops without contact.
    """
    controller = MpcController(MpcParams(solver='ipopt'), VEHICLE)
    closest = np.inf
    for last in range(16, 52, 3):
        record = run_closed_loop(ROCK_ON_THE_LINE, VEHICLE, controller, dubins_baseline(),
                                 command_delay=0.09, commands_stop_at=last)
        assert record.outcome in ('running', 'goal_reached'), (last, record.outcome)
        closest = min(closest, record.min_clearance)
    assert closest > 0.0


def test_every_used_solve_leaves_a_certified_stop_clear_of_the_obstacles():
    controller = MpcController(MpcParams(solver='ipopt', deadline=1.0), VEHICLE)
    wall = ConvexPolygon.rectangle(12.0, 0.0, 1.0, 6.0)
    state = np.array([0.0, 0.0, 3.0, 0.0])
    for k in range(10):
        out = controller.step(state, _straight_reference(x0=state[0]), [wall], now=0.1 * k)
        assert not out.fallback, out.reason
        stop = controller._stop
        j = len(stop.inputs)
        assert 1 <= j <= controller.params.fallback_steps + 1
        plan = rollout(VEHICLE, state, stop.inputs, j, stop.steer_hold, 0.1)
        arc = stopping_arc(VEHICLE, plan[-1], stop.steer_hold, 0.05)
        assert arc[-1, 2] == pytest.approx(0.0, abs=1e-9)
        assert clear_of(VEHICLE, np.vstack([plan[1:], arc]), PackedPolygons([wall]), np.array([0]),
                        controller.params.stop_margin)
        state = out.horizon[1]


def test_a_stop_keeps_a_headway_that_grows_with_its_speed_up_to_the_ocp_margin_and_the_gap_it_has():
    """A driver slower than the braking model runs each stop on by a distance that grows with the speed.

    The stops keep stop_margin at standstill, stop_headway of travel more at speed, no more
    than the OCP's clearance_margin (its plans keep that while driving), and never more than
    the gap the car has (else a car that has less could never be certified to move).
    """
    params = MpcParams(stop_margin=0.1, stop_headway=0.15, clearance_margin=0.3)
    controller = MpcController(params, VEHICLE)
    wall = ConvexPolygon.rectangle(12.0, 0.0, 1.0, 30.0)
    for gap, speed, keeps in [(5.0, 0.0, 0.1), (5.0, 1.0, 0.25), (5.0, -1.0, 0.25), (5.0, 3.0, 0.3),
                              (0.2, 3.0, 0.2 - 1e-3), (0.05, 0.0, 0.05 - 1e-3)]:
        front = 11.5 - gap - (VEHICLE.length - VEHICLE.rear_overhang)
        controller._packed = PackedPolygons([wall])
        controller._hold_gap(np.array([front, 0.0, speed, 0.0]), np.array([0]))
        assert controller._stop_margin(speed) == pytest.approx(keeps, abs=1e-6), (gap, speed)


@pytest.mark.parametrize('steer', [0.0, 0.4, -0.6])
def test_stopping_arc_is_the_bicycle_braking_with_the_steering_held(steer):
    state = np.array([1.0, -2.0, 3.5, 0.8])
    arc = stopping_arc(VEHICLE, state, steer, 0.05)
    fine, h = state.copy(), 1e-4
    while fine[2] > 0:
        fine = bicycle_step(fine, -VEHICLE.max_accel, steer, h, VEHICLE.wheelbase)
    assert np.allclose(arc[-1, [0, 1, 3]], fine[[0, 1, 3]], atol=2e-3)
    assert np.all(np.diff(arc[:, 2]) <= 0) and arc[-1, 2] == pytest.approx(0.0, abs=1e-9)


def test_state_is_predicted_over_the_commands_in_flight():
    # A car at 2 m/s told 0.05 s ago to slow to 1.8 m/s, straight: 0.1 s later it has braked to
    # 1.8 m/s at the limit (in 0.1 s) and covered 0.19 m.
    state = predict_state(VEHICLE, np.array([0.0, 0.0, 2.0, 0.0]), 0.0, 0.1, [(-0.05, 1.8, 0.0)])
    assert state == pytest.approx([0.19, 0.0, 1.8, 0.0], abs=1e-9)


def test_iteration_limit_counts_as_failure_and_never_reaches_the_car():
    controller = MpcController(MpcParams(solver='ipopt', max_iter=1), VEHICLE)
    out = controller.step(np.array([0.0, 0.0, 3.0, 0.0]), _straight_reference(),
                          [ConvexPolygon.rectangle(9.0, 0.0, 1.0, 6.0)], now=0.0)
    assert out.fallback and out.reason in ('solver_failed', 'unsafe_plan')
    assert controller.fallbacks['brake'] == 1 and out.speed < 3.0


class _ReportsUnconverged:
    """Solver stats that say the solve did not converge, whatever it computed."""

    def __init__(self, buffer):
        self._buffer = buffer

    def stats(self):
        return {**self._buffer.stats(), 'success': False, 'return_status': 'stopped'}


@pytest.mark.parametrize('tolerance', [1e-4, 0.0])
def test_an_unconverged_solve_is_used_only_when_its_iterate_is_feasible(tolerance):
    controller = MpcController(MpcParams(solver='ipopt', deadline=1.0, feasible_tolerance=tolerance), VEHICLE)
    for problem in controller.problems:
        problem._buffer = _ReportsUnconverged(problem._buffer)
    out = controller.step(np.array([0.0, 0.0, 3.0, 0.0]), _straight_reference(),
                          [ConvexPolygon.rectangle(9.0, 0.0, 1.0, 6.0)], now=0.0)
    if tolerance:
        assert not out.fallback and out.status == 'feasible_unconverged (stopped)'
        assert controller.accepted_unconverged == 1
    else:
        assert out.fallback and out.reason == 'solver_failed' and controller.accepted_unconverged == 0


def test_an_iterate_that_breaks_the_dynamics_is_not_feasible():
    controller = MpcController(MpcParams(solver='ipopt', deadline=1.0), VEHICLE)
    problem = controller.problems[1]
    seen = {}
    solve = problem.solve

    def keep(*args):
        seen['args'], seen['sol'] = args, solve(*args)
        return seen['sol']
    problem.solve = keep
    controller.step(np.array([0.0, 0.0, 3.0, 0.0]), _straight_reference(),
                    [ConvexPolygon.rectangle(9.0, 0.0, 1.0, 6.0)], now=0.0)
    state, previous_input, reference, A, b, h, m, _ = seen['args']
    p = np.concatenate([state, previous_input, reference.ravel(), A.reshape(-1, 2).ravel(order='F'),
                        b.ravel(), h.ravel(), m.ravel()])
    w = seen['sol'].w.copy()
    assert problem._feasible(w, p)
    w[problem.layout.index['x'][3, 0]] += 0.01      # a state off the bicycle model by 1 cm
    assert not problem._feasible(w, p)


@pytest.mark.parametrize('bad', ['state', 'reference'])
def test_nan_input_brakes_and_is_counted(bad):
    controller = MpcController(MpcParams(solver='ipopt'), VEHICLE)
    state, reference = np.array([0.0, 0.0, 1.5, 0.0]), _straight_reference()
    if bad == 'state':
        state[3] = np.nan
    else:
        reference[4, 0] = np.nan
    out = controller.step(state, reference, [], now=0.0)
    assert out.fallback and out.reason == 'nan_input'
    assert np.isfinite([out.speed, out.yaw_rate, out.accel, out.steer]).all()
    assert out.speed == 0.0 and out.accel == -VEHICLE.max_accel
    assert controller.fallbacks['nan_input'] == 1


def test_outputs_stay_within_the_car_limits():
    controller = MpcController(MpcParams(solver='ipopt'), VEHICLE)
    # A reference far off to the side at twice the top speed asks for everything at once.
    reference = np.column_stack([np.linspace(1, 20, N + 1), np.linspace(5, 30, N + 1),
                                 np.full(N + 1, 8.0), np.full(N + 1, 2.5)])
    state = np.array([0.0, 0.0, 3.9, 0.0])
    for k in range(5):
        out = controller.step(state, reference, [], now=0.1 * k)
        assert abs(out.accel) <= VEHICLE.max_accel + 1e-9
        assert abs(out.steer) <= VEHICLE.max_steer + 1e-9
        assert VEHICLE.min_speed <= out.speed <= VEHICLE.max_speed
        assert out.yaw_rate == pytest.approx(out.speed * np.tan(out.steer) / VEHICLE.wheelbase)
        state = out.horizon[1]


def test_closed_loop_weaves_past_obstacles_to_the_goal_without_contact():
    """A hand-made course: two obstacles beside a straight line.

    The Dubins reference runs straight past them, so the controller must keep its margin while
    tracking.
    """
    scenario = Scenario(name='two_beside', start=np.array([0.0, 0.0, 0.0]), goal=np.array([30.0, 0.0, 0.0]),
                        obstacles=[Circle([10.0, 2.6], 1.0), ConvexPolygon.rectangle(19.0, -2.7, 2.0, 2.0, 0.3)],
                        bounds=np.array([-10.0, -15.0, 45.0, 15.0]), time_limit=30.0)
    # Timing is the benchmark's business; here a generous deadline keeps a loaded machine out.
    controller = MpcController(MpcParams(solver='ipopt', deadline=0.5), VEHICLE)
    record = run_closed_loop(scenario, VEHICLE, controller, dubins_baseline())
    assert record.outcome == 'goal_reached'
    assert record.min_clearance > 0.0
    assert record.failures == 0, record.fallbacks
    assert record.rejected_commands == 0
    assert max(record.obstacles) >= 1


def test_a_warmed_up_controller_meets_every_slot_count_without_new_memory_and_as_if_fresh():
    # The first solve of a problem allocates its solver's workspace (1 to 2.3 MB each): warmed
    # up, a node's memory stays flat when a slot count is first met, minutes into a run.
    params = MpcParams(solver='fatrop', deadline=1.0)
    warmed, fresh = MpcController(params, VEHICLE), MpcController(params, VEHICLE)
    warmed.warm_up()
    assert not warmed.fallbacks and not warmed.solve_failures and warmed.accepted_unconverged == 0
    rocks = [ConvexPolygon.rectangle(6.0 + 2.0 * j, (-1) ** j * 3.0, 1.0, 1.0) for j in range(params.max_obstacles)]
    state, reference = np.array([0.0, 0.0, 3.0, 0.0]), _straight_reference()
    slot_counts = [3, 1, 0, 2]
    # The fresh controller first, so that what every controller allocates once is not counted.
    expected = [fresh.step(state, reference, rocks[:k], now=0.1 * i).horizon for i, k in enumerate(slot_counts)]
    before = resident_mb(os.getpid())
    outs = [warmed.step(state, reference, rocks[:k], now=0.1 * i) for i, k in enumerate(slot_counts)]
    assert resident_mb(os.getpid()) - before < 0.5
    assert [out.obstacles for out in outs] == slot_counts
    assert all(np.array_equal(out.horizon, horizon) for out, horizon in zip(outs, expected))


def test_the_dcbf_smooth_distance_stays_finite_and_close_far_from_a_polygon():
    from nmpcb_controller.formulations.mpc_dcbf import Block
    params = MpcParams(formulation='mpc_dcbf', solver='ipopt')
    square = ConvexPolygon.rectangle(0.0, 0.0, 1.0, 1.0)
    A, b = square.A, square.b
    for far in (3.0, 1000.0):
        smooth = float(Block(params, VEHICLE)._smooth_distance(ca.DM(A), ca.DM(b), ca.DM([far, 0.0])))
        # A smooth maximum of the facet distances: above the largest, by at most log(facets)/kappa.
        assert far - 0.5 <= smooth <= far - 0.5 + np.log(len(b)) / params.dcbf_sharpness
