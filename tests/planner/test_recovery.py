"""Deadlock recovery in the planner's core and in the in-process closed loop.

A lack of progress is found, the car backs out along a clear way and takes a route around that
it can drive, and a goal no route reaches is given up. The closed loops run the stack as the
graph does (the network, MDD-I, the paper's config), with known obstacles and, for the boxed
goal, perceived ones too: perception forgets what it saw within seconds, and the route search
keeps what it lets go (`ObstacleMemory`). The same in the real-time graph: test_recovery_graph.py.
"""
from dataclasses import replace

import numpy as np
import pytest

from nmpcb_common.geometry import ConvexPolygon, clearance
from nmpcb_common.vehicle import VehicleParams
from nmpcb_controller.controller import MpcController
from nmpcb_controller.ocp import MpcParams
from nmpcb_evaluation.bench.tables import Setup, make_planner, scenario_of
from nmpcb_evaluation.closed_loop import SimulatedPerception, run_closed_loop
from nmpcb_evaluation.testing import BENT_WALL, BOX, DEADLOCK_GOAL, deadlock_scenario
from nmpcb_planner.recovery import NORMAL, REVERSE, ROUTE, UNREACHABLE, ObstacleMemory, Recovery, RecoveryParams

CAR = VehicleParams()
PARAMS = RecoveryParams()
GOAL = DEADLOCK_GOAL
WALL = BENT_WALL[0]


def _recovery(**changes) -> Recovery:
    return Recovery(replace(PARAMS, **changes), CAR, turning_radius=1.2 * CAR.min_turning_radius,
                    goal_decel=1.0, path_step=0.25, goal_tolerance=1.0)


def test_a_car_that_comes_nearer_the_goal_is_left_alone():
    recovery = _recovery()
    for k in range(200):
        pose = np.array([0.2 * k, 0.0, 0.0])             # 2 m/s
        assert recovery.step(pose, GOAL, [], 0.1 * k) is None
    assert recovery.mode == NORMAL and recovery.deadlocks == 0


@pytest.mark.parametrize('motion', ['stall', 'loop'])
def test_a_stall_or_a_loop_is_a_deadlock_after_the_window(motion):
    recovery = _recovery()
    found = None
    for k in range(200):
        t = 0.1 * k
        angle = 0.3 * t
        pose = (np.array([10.0, 0.0, 0.0]) if motion == 'stall'
                else np.array([10.0 + 5 * np.sin(angle), 5 - 5 * np.cos(angle), angle]))   # circles, 5 m radius
        if recovery.step(pose, GOAL, [], t) is not None:
            found = t
            break
    # A stall from the start; a loop once its nearest point to the goal is passed (a quarter turn).
    latest = PARAMS.progress_window + (0.2 if motion == 'stall' else np.pi / 2 / 0.3 + 0.2)
    assert found is not None and PARAMS.progress_window <= found <= latest
    assert recovery.deadlocks == 1


def _stall_before_the_wall(recovery, until: float):
    pose = np.array([15.0, 0.0, 0.0])                    # the front bumper 0.7 m from the wall
    for k in range(int(until / 0.1)):
        step = recovery.step(pose, GOAL, [WALL], 0.1 * k)
    return pose, step


def test_a_stalled_car_backs_out_along_a_clear_way_then_takes_a_route_round():
    recovery = _recovery()
    pose, step = _stall_before_the_wall(recovery, PARAMS.progress_window + 0.5)
    assert step.source == REVERSE and recovery.mode == REVERSE
    plan = step.plan
    assert np.all(plan.speeds[:-1] < 0) and plan.speeds[-1] == 0.0      # backwards, to a stop
    assert np.allclose(plan.poses[:, 2], 0.0) and np.all(np.diff(plan.poses[:, 0]) < 0)
    assert all(clearance(CAR.footprint(*p), [WALL]) >= PARAMS.reverse_clearance for p in plan.poses)
    # Backed out far enough, a route leaves the way the car faces, round the wall's end.
    t = PARAMS.progress_window + 0.3
    for x in np.arange(15.0, 3.0, -0.25):
        step = recovery.step(np.array([x, 0.0, 0.0]), GOAL, [WALL], t)
        t += 0.25
        if step.source == ROUTE:
            break
    assert step.source == ROUTE
    route = step.plan.poses
    assert np.any(np.abs(route[:, 1]) > 8.0 + CAR.width / 2)              # beyond the wall's end
    assert np.min(WALL.signed_distance(route[:, :2])) >= CAR.width / 2 + PARAMS.route_clearance - 0.3
    assert np.all(step.plan.speeds[:-1] > 0) and np.all(step.plan.speeds <= PARAMS.route_speed + 1e-9)


def test_the_route_round_a_pocket_is_one_the_car_can_drive_from_where_it_backed_out_to():
    # Stalled in the bent wall's pocket, turned towards its lower wing (as the stack stalls):
    # the grid's route turns south on the spot, tighter than the car can.
    recovery = _recovery()
    stalled = np.array([15.6, -3.3, -0.69])
    for k in range(int((PARAMS.progress_window + 0.5) / 0.1)):
        step = recovery.step(stalled, GOAL, BENT_WALL, 0.1 * k)
    assert step.source == REVERSE
    back = -np.array([np.cos(stalled[2]), np.sin(stalled[2])])
    t = PARAMS.progress_window + 0.6
    for s in np.arange(0.25, PARAMS.reverse_distance + 0.25, 0.25):
        pose = np.array([*(stalled[:2] + s * back), stalled[2]])
        step = recovery.step(pose, GOAL, BENT_WALL, t)
        t += 0.25
        if step.source == ROUTE:
            break
    assert step.source == ROUTE
    poses = step.plan.poses
    assert np.hypot(*(poses[0, :2] - pose[:2])) < 0.3 and abs(poses[0, 2] - pose[2]) < 0.1
    turn = np.abs(np.diff(np.unwrap(poses[:, 2]))) / np.maximum(np.hypot(*np.diff(poses[:, :2], axis=0).T), 1e-9)
    assert np.max(turn[:-1]) <= 1.0 / recovery.turning_radius        # drawn at 1.2 times it, joins included
    assert min(clearance(CAR.footprint(*p), BENT_WALL) for p in poses) >= PARAMS.route_clearance
    assert np.hypot(*(poses[-1, :2] - GOAL[:2])) < 1.0


def test_a_route_drawn_while_backing_out_of_a_cul_de_sac_never_loops():
    # The benchmarks' trap 0 on the paper's car: backed out to 6.5 m, the only hop onto the route
    # round the trap went once round a circle first, which took the graph's car out of its time.
    setup = Setup.of('sim_paper')
    car, planner = setup.vehicle, setup.planner
    recovery = Recovery(planner.recovery, car, planner.radius_factor * car.min_turning_radius,
                        planner.goal_decel, planner.path_step, planner.goal_tolerance)
    scenario = scenario_of('trap', 0)
    goal = np.asarray(scenario.goal, dtype=float)
    routes = 0
    for x in np.arange(5.5, 7.6, 0.25):
        pose = np.array([x, -0.14, -0.03])
        route = recovery._search(pose, goal, scenario.obstacles, forward_only=True, drivable=True)
        if route is None:
            continue                                # the car backs on
        routes += 1
        step = np.diff(route, axis=0)
        heading = np.unwrap(np.arctan2(step[:, 1], step[:, 0]))
        net = np.angle(np.exp(1j * (heading[-1] - heading[0])))
        assert np.sum(np.abs(np.diff(heading))) - abs(net) < np.pi, x
        assert np.sum(np.hypot(*step.T)) < 1.2 * np.hypot(*(goal[:2] - pose[:2])), x
    assert routes >= 3


@pytest.mark.parametrize('held', ['short_of_the_end', 'where_it_stalled'])
def test_backing_out_ends_where_a_controller_holds_the_car_or_it_does_not_back(held):
    # The graph's controller holds still within its tolerance of a plan's end (trap 0 stood there
    # for 40 s); a controller that refuses to back leaves the car where it stalled.
    recovery = _recovery(route_look_spacing=100.0)          # one look for a route, at the start
    pose, step = _stall_before_the_wall(recovery, PARAMS.progress_window + 0.5)
    assert step.source == REVERSE
    t = PARAMS.progress_window + 0.5
    if held == 'short_of_the_end':
        pose = pose - [recovery._reverse_length - 0.8 * recovery.goal_tolerance, 0.0, 0.0]
    steps = []
    while t < 2.5 * PARAMS.progress_window and (not steps or steps[-1].source == REVERSE):
        steps.append(recovery.step(pose, GOAL, [WALL], t))
        t += 0.1
    assert steps[-1].source == ROUTE
    waited = 0.1 * (len(steps) - 1)
    if held == 'short_of_the_end':
        assert waited < 0.15
    else:
        assert PARAMS.progress_window - 0.6 <= waited <= PARAMS.progress_window + 0.2


def test_a_car_stuck_nearer_than_the_reverse_clearance_still_backs_away():
    recovery = _recovery()
    front = CAR.length - CAR.rear_overhang
    pose = np.array([WALL.vertices[:, 0].min() - front - 0.02, 0.0, 0.0])    # the bumper 2 cm from the wall
    assert clearance(CAR.footprint(*pose), [WALL]) < PARAMS.reverse_clearance
    for k in range(int((PARAMS.progress_window + 0.5) / 0.1)):
        step = recovery.step(pose, GOAL, [WALL], 0.1 * k)
    assert step.source == REVERSE and np.all(step.plan.speeds[:-1] < 0)
    assert step.plan.poses[0, 0] - step.plan.poses[-1, 0] > 1.0


def test_with_nothing_clear_behind_the_route_comes_at_once():
    behind = ConvexPolygon.rectangle(13.6, 0.0, 1.0, 4.0)                # 0.1 m behind the rear bumper
    recovery = _recovery()
    pose = np.array([15.0, 0.0, 0.0])
    for k in range(int((PARAMS.progress_window + 0.5) / 0.1)):
        step = recovery.step(pose, GOAL, [WALL, behind], 0.1 * k)
    assert step.source == ROUTE


def test_a_goal_no_route_reaches_is_given_up_and_taken_up_again_when_a_way_opens():
    recovery = _recovery()
    pose = np.array([31.0, 0.0, 0.0])
    for k in range(int((PARAMS.progress_window + 0.5) / 0.1)):
        step = recovery.step(pose, GOAL, BOX, 0.1 * k)
    assert step.source == UNREACHABLE and recovery.mode == UNREACHABLE
    assert len(step.plan.times) == 1 and step.plan.speeds[0] == 0.0 and np.allclose(step.plan.end, pose)
    opened = BOX[:2] + BOX[3:]                                           # the wall facing the car is gone
    step = recovery.step(pose, GOAL, opened, PARAMS.progress_window + 0.5 + PARAMS.route_replan_period)
    assert step.source == ROUTE


def _straight(start: np.ndarray, end: np.ndarray) -> np.ndarray:
    s = np.linspace(0.0, 1.0, 200)[:, None]
    return np.column_stack([start[:2] + s * (end[:2] - start[:2]), np.zeros(len(s))])


def test_a_way_to_the_goal_through_a_wall_is_left_for_a_route_round_it_at_once():
    pose = np.array([2.0, 0.0, 0.0])                     # the wall 12 m ahead, the goal behind it
    recovery = _recovery()
    step = recovery.round_blocked(pose, GOAL, _straight(pose, GOAL), [WALL], 0.0)
    assert step.source == ROUTE and recovery.mode == ROUTE and recovery.deadlocks == 0 and recovery.blocked_ways == 1
    poses = step.plan.poses
    assert np.hypot(*(poses[0, :2] - pose[:2])) < 0.3 and abs(poses[0, 2]) < 0.1     # driven from the car on
    assert min(clearance(CAR.footprint(*p), [WALL]) for p in poses) >= PARAMS.route_clearance
    assert np.hypot(*(poses[-1, :2] - GOAL[:2])) < 1.0
    # It is followed as a route after a deadlock is, until the car is clear_distance nearer the goal.
    assert recovery.step(pose + [1.0, 0.0, 0.0], GOAL, [WALL], 0.1).source == ROUTE
    # A usable target of the planner's own ends it at once.
    released = _recovery()
    released.round_blocked(pose, GOAL, _straight(pose, GOAL), [WALL], 0.0)
    released.release(pose, GOAL, 0.1)
    assert released.mode == NORMAL and not released.guiding
    assert released.step(pose, GOAL, [WALL], 0.2) is None
    past_the_wall = np.array([19.0, 9.5, 0.0])
    assert np.hypot(*(GOAL[:2] - past_the_wall[:2])) < np.hypot(*(GOAL[:2] - pose[:2])) - PARAMS.clear_distance
    assert recovery.step(past_the_wall, GOAL, [WALL], 0.2) is None


@pytest.mark.parametrize('case', ['clear_way', 'turned_off', 'just_looked'])
def test_a_clear_way_is_kept_and_a_blocked_one_is_looked_at_no_more_often_than_the_replan_period(case):
    recovery = _recovery(route_round_blocked_goal=case != 'turned_off')
    pose = np.array([2.0, 0.0, 0.0])
    obstacles = [] if case == 'clear_way' else [WALL]
    if case == 'just_looked':
        recovery.round_blocked(pose, GOAL, _straight(pose, GOAL), [WALL, *BOX], 0.0)       # no way round: none
        assert recovery.mode == NORMAL
    t = PARAMS.route_replan_period - 0.1 if case == 'just_looked' else 0.0
    assert recovery.round_blocked(pose, GOAL, _straight(pose, GOAL), obstacles, t) is None
    assert recovery.mode == NORMAL


def test_the_parameters_are_checked():
    with pytest.raises(ValueError):
        RecoveryParams(progress_window=0.0)
    with pytest.raises(ValueError):
        RecoveryParams(route_clearance=-0.1)
    with pytest.raises(ValueError):
        RecoveryParams(route_memory_time=-1.0)


# --- what the route search knows -------------------------------------------------------------

SIDE = ConvexPolygon.rectangle(10.0, 5.0, 4.0, 0.2)
OTHER_SIDE = ConvexPolygon.rectangle(10.0, -5.0, 4.0, 0.2)


def test_an_obstacle_perception_lets_go_is_known_to_the_route_search_for_the_memory_time():
    memory = ObstacleMemory(keep=60.0, tolerance=0.25)
    assert memory.update([SIDE, OTHER_SIDE], [1, 2], [False, False], 0.0) == [SIDE, OTHER_SIDE]
    assert memory.update([OTHER_SIDE], [2], [False], 1.0) == [OTHER_SIDE, SIDE]        # let go, still known
    assert memory.update([], [], [], 60.0) == [SIDE, OTHER_SIDE]
    assert memory.update([], [], [], 60.5) == [OTHER_SIDE]                             # 60.5 s since it came
    assert memory.update([], [], [], 61.5) == []
    memory.update([SIDE], [1], [False], 62.0)
    memory.reset()
    assert memory.update([], [], [], 62.1) == [] and len(memory) == 0


def test_an_outline_merged_into_another_walkers_and_no_memory_are_not_kept():
    memory = ObstacleMemory(keep=60.0, tolerance=0.25)
    piece = ConvexPolygon.rectangle(10.0, 5.0, 1.0, 0.1)
    memory.update([piece], [1], [False], 0.0)
    assert memory.update([SIDE], [2], [False], 0.1) == [SIDE]                 # refitted into the longer one
    nearly = SIDE.translated(np.array([0.0, 0.2]))                            # refitted within the tolerance
    memory.update([nearly], [5], [False], 0.15)
    assert memory.update([SIDE], [2], [False], 0.16) == [SIDE]
    beside = SIDE.translated(np.array([0.0, 0.4]))                            # beyond it: another outline
    memory.update([beside], [6], [False], 0.17)
    assert memory.update([SIDE], [2], [False], 0.18) == [SIDE, beside]
    memory.reset()
    memory.update([SIDE], [2], [False], 0.19)
    walker = ConvexPolygon.rectangle(0.0, 3.0, 0.5, 0.5)
    memory.update([SIDE, walker], [2, 3], [False, False], 0.2)               # not yet judged moving
    memory.update([SIDE, walker.translated(np.array([0.1, 0.0]))], [2, 3], [False, True], 0.3)
    assert memory.update([SIDE], [2], [False], 0.4) == [SIDE]                 # it walked away: no ghost
    assert ObstacleMemory(keep=0.0, tolerance=0.25).update([SIDE], [2], [False], 0.0) == [SIDE]
    forgetful = ObstacleMemory(keep=0.0, tolerance=0.25)
    forgetful.update([SIDE], [2], [False], 0.0)
    assert forgetful.update([], [], [], 0.1) == []


# --- in the closed loop --------------------------------------------------------------------

def _stack():
    """Return the stack as the graph runs it: Neural Dubins with its network, MDD-I, the paper's config."""
    setup = Setup.of('sim_paper')
    return make_planner('neural_dubins', setup), MpcController(setup.mpc, setup.vehicle)


@pytest.mark.slow
def test_the_car_backs_out_of_a_wall_too_wide_and_reaches_the_goal_round_it():
    planner, controller = _stack()
    record = run_closed_loop(deadlock_scenario(BENT_WALL, 'wide_wall'), CAR, controller, planner,
                             sim_params=Setup.of('sim_paper').sim)
    assert record.outcome == 'goal_reached', record.outcome
    assert planner.recovery.deadlocks >= 1
    assert np.min(record.trajectory[:, 2]) < -0.3                      # it backed out
    assert np.max(np.abs(record.trajectory[:, 1])) > 8.0               # round the wall's end
    assert record.min_clearance >= MpcParams().clearance_margin - 0.05


@pytest.mark.slow
def test_an_unreachable_goal_is_given_up_in_the_configured_time_with_the_car_still():
    planner, controller = _stack()
    record = run_closed_loop(deadlock_scenario(BOX, 'boxed_goal'), CAR, controller, planner,
                             sim_params=Setup.of('sim_paper').sim)
    assert record.outcome == 'goal_unreachable'
    # Given up one progress window after the car last came progress_distance nearer the goal (as
    # the watch counts it), then braked to a stop.
    best, last_progress = np.inf, 0.0
    for k, (x, y, speed, _) in enumerate(record.trajectory):
        distance = np.hypot(x - GOAL[0], y - GOAL[1])
        if distance <= best - PARAMS.progress_distance:
            best, last_progress = distance, 0.1 * k
    braking = np.max(np.abs(record.trajectory[:, 2])) / CAR.max_accel + 0.5
    assert record.time <= last_progress + PARAMS.progress_window + 0.3 + braking
    assert abs(record.trajectory[-1, 2]) < 0.05 and record.min_clearance > 0.0


@pytest.mark.slow
def test_a_perceived_boxed_goal_is_given_up_once_the_car_has_been_round_the_box():
    # Perception keeps what it saw for seconds and within its range: without the route search's
    # memory some side of the box is always forgotten, and the car circles it to the time limit.
    planner, controller = _stack()
    setup = Setup.of('sim_paper')
    record = run_closed_loop(deadlock_scenario(BOX, 'boxed_goal'), CAR, controller, planner, sim_params=setup.sim,
                             perception=SimulatedPerception(setup.lidar, setup.perception))
    assert record.outcome == 'goal_unreachable', record.outcome
    assert abs(record.trajectory[-1, 2]) < 0.05 and record.min_clearance > 0.0


@pytest.mark.slow
def test_a_goal_inside_the_turning_circle_is_reached_by_backing_out_first_not_by_a_loop():
    planner, controller = _stack()
    radius = planner.radius
    bearing = -np.pi / 2 + 1.2
    goal = np.array([0.0, radius]) + (radius - 2.0) * np.array([np.cos(bearing), np.sin(bearing)])
    scenario = replace(deadlock_scenario([], 'beside'), goal=np.array([*goal, 0.0]), time_limit=40.0)
    record = run_closed_loop(scenario, CAR, controller, planner, sim_params=Setup.of('sim_paper').sim)
    assert record.outcome == 'goal_reached', record.outcome
    assert np.min(record.trajectory[:, 2]) < -0.3                      # it backed out
    # A loop of two turning radii beside the car would have taken it that far.
    extent = np.max(np.abs(record.trajectory[:, :2] - record.trajectory[0, :2]), axis=0)
    assert np.all(extent < radius), extent
