import numpy as np
import pytest
import torch

from nmpcb_common.geometry import Circle
from nmpcb_common.vehicle import VehicleParams
from nmpcb_planner.planner import GoalRefused, NeuralDubinsPlanner, PlannerParams

START = np.array([0.0, 0.0, 0.0, 0.0])     # x, y, v, theta
GOAL = np.array([40.0, 0.0, 0.0])


def _planner(model_path, head_output=None):
    """Return a planner whose network's last layer, with `head_output`, always gives that output."""
    planner = NeuralDubinsPlanner(PlannerParams(model_path=str(model_path)), VehicleParams())
    if head_output is not None:
        head = planner.checkpoint.model.head
        with torch.no_grad():
            head.weight.zero_()
            head.bias.copy_(torch.tensor(head_output))
    return planner


def _straight_ahead_target(planner):
    """Where the output [1, 0, 1, 0] (one lookahead along the start-goal axis) lands from START."""
    return START[:2] + [planner.checkpoint.encoding.lookahead * 40.0, 0.0]


def test_network_target_is_used_when_clear(untrained_model):
    planner = _planner(untrained_model, [1.0, 0.0, 1.0, 0.0])
    ref = planner.plan(START, GOAL, [Circle([20.0, 10.0], 2.0)], 5.0)
    assert ref.source == 'network' and not ref.fallback
    assert np.allclose(ref.target[:2], _straight_ahead_target(planner), atol=1e-4)
    assert np.allclose(ref.plan.poses[0], [0, 0, 0]) and ref.plan.times[0] == 5.0
    assert np.all(np.diff(ref.plan.times) > 0) and np.allclose(ref.plan.speeds, 3.0)
    assert sum(planner.fallbacks.values()) == 0


def test_target_inside_an_obstacle_falls_back_and_is_counted(untrained_model):
    planner = _planner(untrained_model, [1.0, 0.0, 1.0, 0.0])
    blocker = Circle(_straight_ahead_target(planner), 1.5)
    ref = planner.plan(START, GOAL, [blocker], 0.0)
    assert ref.fallback == 'target_in_obstacle' and ref.source == 'goal'
    assert np.allclose(ref.target, GOAL)
    assert planner.fallbacks['target_in_obstacle'] == 1


def test_last_good_target_stands_in(untrained_model):
    planner = _planner(untrained_model, [1.0, 0.0, 1.0, 0.0])
    first = planner.plan(START, GOAL, [], 0.0)
    # Mid-episode the network's output turns non-finite (its run-time tick stands in for it).
    planner._tick = lambda state, pose: (np.full(4, np.nan), state)
    ref = planner.plan(START, GOAL, [], 0.1)
    assert ref.fallback == 'target_not_finite' and ref.source == 'last_target'
    assert np.allclose(ref.target, first.target)


def test_non_finite_prediction_falls_back(untrained_model):
    planner = _planner(untrained_model, [float('nan'), 0.0, 1.0, 0.0])
    ref = planner.plan(START, GOAL, [], 0.0)
    assert ref.fallback == 'target_not_finite' and ref.source == 'goal'
    assert np.all(np.isfinite(ref.plan.poses)) and planner.fallbacks['target_not_finite'] == 1


def test_target_behind_the_car_is_a_loop_and_rejected(untrained_model):
    planner = _planner(untrained_model, [-1.0, 0.0, 1.0, 0.0])
    ref = planner.plan(START, GOAL, [], 0.0)
    assert ref.fallback == 'target_unreachable' and ref.source == 'goal'


def test_goal_inside_an_obstacle_is_refused(untrained_model):
    planner = _planner(untrained_model)
    with pytest.raises(GoalRefused, match='inside an obstacle'):
        planner.plan(START, GOAL, [Circle(GOAL[:2], 2.0)], 0.0)


def test_near_the_goal_plans_to_it_and_holds_once_there(untrained_model):
    planner = _planner(untrained_model)
    near = np.array([37.0, 0.0, 2.0, 0.0])
    ref = planner.plan(near, GOAL, [], 0.0)
    assert ref.source == 'goal' and np.allclose(ref.plan.poses[-1], GOAL) and ref.plan.speeds[-1] == 0.0
    arrived = np.array([39.5, 0.1, 0.5, 0.0])
    held = planner.plan(arrived, GOAL, [], 1.0)
    assert held.source == 'hold' and len(held.plan.poses) == 1 and held.plan.speeds[0] == 0.0
    assert np.allclose(held.plan.poses[0], [39.5, 0.1, 0.0])


def test_obstacle_unaware_baseline_goes_straight_to_the_goal():
    planner = NeuralDubinsPlanner(PlannerParams(), VehicleParams(), use_network=False)
    ref = planner.plan(START, GOAL, [Circle([20.0, 0.0], 2.0)], 0.0)
    assert ref.source == 'goal' and np.allclose(ref.plan.poses[:, 1], 0.0) and np.allclose(ref.plan.poses[-1], GOAL)


def _inside_the_left_turning_circle(planner, depth):
    """Return a state [x, y, v, theta] heading +x, and its left turning circle's centre.

    The circle holds GOAL `depth` inside its rim, 1.2 rad round it: every Dubins path to the goal
    loops from there.
    """
    bearing = -np.pi / 2 + 1.2
    centre = GOAL[:2] - (planner.radius - depth) * np.array([np.cos(bearing), np.sin(bearing)])
    car = centre - (0.0, planner.radius)
    return np.array([car[0], car[1], 2.0, 0.0]), centre


@pytest.mark.parametrize('approach_tolerance, blocked', [(0.5, False), (0.0, False), (0.5, True)])
def test_a_goal_just_inside_a_turning_circle_is_passed_near_along_one_turn(untrained_model, approach_tolerance,
                                                                           blocked):
    planner = NeuralDubinsPlanner(PlannerParams(model_path=str(untrained_model), approach_tolerance=approach_tolerance),
                                  VehicleParams())
    state, centre = _inside_the_left_turning_circle(planner, 0.3)
    radius = planner.radius
    # An obstacle on the turn, half way round it, blocks the way ahead from backing out too: the loop.
    half_way = centre + radius * np.array([np.cos(-np.pi / 2 + 0.6), np.sin(-np.pi / 2 + 0.6)])
    ref = planner.plan(state, GOAL, [Circle(half_way, 0.5)] if blocked else [], 0.0)
    miss = np.hypot(*(ref.plan.poses[-1, :2] - GOAL[:2]))
    length = np.hypot(*np.diff(ref.plan.poses[:, :2], axis=0).T).sum()
    if blocked:
        assert ref.source == 'goal' and miss < 1e-6 and length > 2 * np.pi * radius
    elif approach_tolerance:
        assert ref.source == 'goal' and miss == pytest.approx(0.3, abs=1e-6) and length < 1.2 * radius + 0.25
    else:
        assert ref.source == 'goal_reverse'


def test_a_goal_deep_inside_a_turning_circle_is_reached_by_backing_out_first(untrained_model):
    planner = _planner(untrained_model)
    state, _ = _inside_the_left_turning_circle(planner, 2.0)
    ref = planner.plan(state, GOAL, [], 0.0)
    assert ref.source == 'goal_reverse' and np.all(ref.plan.speeds <= 0.0)
    assert np.allclose(ref.plan.poses[:, 2], 0.0) and np.all(np.diff(ref.plan.poses[:, 0]) < 0)
    # From where the plan ends, the goal needs no loop.
    stop = np.array([ref.target[0], ref.target[1], 0.0])
    path, _ = planner._loop_free_path(stop, GOAL)
    assert path is not None
    ahead = planner.plan(np.array([*stop[:2], 0.0, 0.0]), GOAL, [], 1.0)
    assert ahead.source == 'goal'
    assert np.hypot(*(ahead.plan.poses[-1, :2] - GOAL[:2])) <= planner.params.approach_tolerance
    # Nothing clear behind: the loop.
    walled = planner.plan(state, GOAL, [Circle(state[:2] - (3.0, 0.0), 1.5)], 2.0)
    loop = np.hypot(*np.diff(walled.plan.poses[:, :2], axis=0).T).sum()
    assert walled.source == 'goal' and loop > 2 * np.pi * planner.radius


def test_shipped_model_scales_to_the_small_car():
    """The scene frame makes the 1/10 problem the same numbers.

    The shipped model's targets for a 1/10 copy of a scene (car included) are the paper-scale
    targets / 10.
    """
    from nmpcb_sim.generators import GeneratorParams, generate_square
    big_car = VehicleParams()
    small_car = VehicleParams(**{k: (v * 0.1 if k in ('wheelbase', 'length', 'width', 'rear_overhang') else v)
                                 for k, v in vars(big_car).items()})
    big = NeuralDubinsPlanner(PlannerParams(), big_car)
    small = NeuralDubinsPlanner(PlannerParams(target_clearance=0.05), small_car)
    scenes = generate_square(7), generate_square(7, GeneratorParams(scale=0.1))
    for planner, scene, scale in ((big, scenes[0], 1.0), (small, scenes[1], 0.1)):
        state = np.array([scene.start[0], scene.start[1], 0.0, scene.start[2]])
        planner.targets = [planner.plan(state, scene.goal, scene.obstacles, 0.0).target]
        for k in range(1, 6):
            state = state + [scale * np.cos(state[3]), scale * np.sin(state[3]), 0.0, 0.0]
            planner.targets.append(planner.plan(state, scene.goal, scene.obstacles, 0.1 * k).target)
    big_targets, small_targets = np.array(big.targets), np.array(small.targets)
    assert np.allclose(small_targets[:, :2] * 10.0, big_targets[:, :2], atol=0.05)
    assert np.allclose(small_targets[:, 2], big_targets[:, 2], atol=1e-3)


def test_a_planner_reused_for_another_run_with_the_same_goal_plans_as_a_fresh_one():
    """Every line scenario ends at the same goal: a run must not go on with the last one's episode."""
    from nmpcb_controller.controller import MpcController
    from nmpcb_controller.ocp import MpcParams
    from nmpcb_evaluation.closed_loop import run_closed_loop
    from nmpcb_sim.generators import generate_line
    vehicle = VehicleParams()
    first, second = generate_line(3), generate_line(10)
    assert np.array_equal(first.goal, second.goal)
    controller = MpcController(MpcParams(solver='ipopt', deadline=10.0), vehicle)
    reused = NeuralDubinsPlanner(PlannerParams(), vehicle)
    run_closed_loop(first, vehicle, controller, reused)
    again = run_closed_loop(second, vehicle, controller, reused)
    fresh = run_closed_loop(second, vehicle, controller, NeuralDubinsPlanner(PlannerParams(), vehicle))
    assert again.outcome == fresh.outcome
    assert np.allclose(again.trajectory, fresh.trajectory)
