"""The RDA planner core: safety of its plans on the true rectangle, and surviving failures."""
import math

import numpy as np
import pytest

from nmpcb_common.geometry import Circle, ConvexPolygon, polygon_distance
from nmpcb_common.vehicle import VehicleParams
from nmpcb_planner.rda import CONVERGED, FAILED, RdaParams, RdaPlanner, closed_loop_planner

VEHICLE = VehicleParams()
GOAL = np.array([40.0, 0.0, 0.0])


@pytest.fixture(scope='module')
def planner():
    return RdaPlanner(RdaParams(reference='dubins'), VEHICLE)


def _drive(planner, obstacles, steps):
    """Receding horizon on the planner's own model: the car follows each plan's first step."""
    planner.reset()
    state = np.array([0.0, 0.0, 0.0, 0.0])
    plans = []
    for k in range(steps):
        plan = planner.plan(state, GOAL, obstacles, 0.1 * k)
        plans.append(plan)
        if not plan.fallback:
            state = plan.states[1].copy()
    return plans, state


def _horizon_clearance(plan, obstacles):
    return min(polygon_distance(VEHICLE.footprint(x, y, th), o.as_polygon(32) if isinstance(o, Circle) else o)
               for x, y, _, th in plan.states[1:] for o in obstacles)


@pytest.mark.parametrize('obstacles', [
    [ConvexPolygon.rectangle(10.0, 0.3, 2.0, 3.0)],                                # square across the line
    [ConvexPolygon([[9.0, -2.0], [11.0, 0.5], [8.5, 1.5]]), Circle([17.0, -1.0], 1.2)],
], ids=['block', 'triangle_and_circle'])
def test_plans_keep_the_safety_distance_across_a_straight_reference(planner, obstacles):
    p = planner.params
    plans, state = _drive(planner, obstacles, 80)
    used = [plan for plan in plans if not plan.fallback]
    assert len(used) >= 0.9 * len(plans)
    for plan in used:
        assert _horizon_clearance(plan, obstacles) >= p.min_sd - p.clearance_slack
    assert sum(plan.status == CONVERGED for plan in used) >= 0.5 * len(used)
    far_side = max(float(np.max(o.as_polygon(32).vertices[:, 0] if isinstance(o, Circle) else o.vertices[:, 0]))
                   for o in obstacles)
    assert state[0] > far_side, 'the car should get past the obstacles, not stop in front of them'


def test_the_global_reference_leads_round_a_wall_the_straight_line_runs_into():
    wall = [ConvexPolygon.rectangle(12.0, 1.0, 1.5, 10.0)]        # |y| < 6: no room to swerve on the line
    planner = RdaPlanner(RdaParams(), VEHICLE)
    plans, state = _drive(planner, wall, 120)
    assert all(plan.reference == 'global' and not plan.fallback for plan in plans)
    assert (min(_horizon_clearance(plan, wall) for plan in plans)
            >= planner.params.min_sd - planner.params.clearance_slack)
    assert state[0] > 14.0
    # The reference path kept its distance too: the rear axle at least the inflation away.
    path = planner._global_path
    assert (np.min(wall[0].signed_distance(path[1:]))
            >= planner.params.global_inflation - planner.params.global_resolution)


def test_the_global_path_ends_in_a_turn_and_a_straight_into_the_goal(planner):
    # A grid path that ends in a right angle the car cannot turn: east, then north to the goal.
    step = planner.params.path_step
    east = np.column_stack([np.arange(0.0, 20.0, step), np.zeros(80)])
    north = np.column_stack([np.full(40, 20.0), np.arange(0.0, 10.0, step) + step])
    corner = np.vstack([east, north])
    goal = corner[-1]
    inflation = planner.params.global_inflation
    path = planner._with_approach(corner, goal, [], inflation)
    np.testing.assert_allclose(path[-1], goal, atol=1e-9)
    heading = np.unwrap(np.arctan2(*np.diff(path, axis=0)[:, ::-1].T))
    curvature = np.abs(np.diff(heading)) / np.hypot(*np.diff(path, axis=0).T)[1:]
    assert np.max(curvature) <= 1.05 / (planner.params.radius_factor * VEHICLE.min_turning_radius)
    # An obstacle beside the goal leaves no clear approach: the path stays as it was.
    beside = [Circle([goal[0], goal[1] - 1.5], 0.5)]
    np.testing.assert_array_equal(planner._with_approach(corner, goal, beside, inflation), corner)


def test_rda_and_mdd1_reach_the_goal_of_a_line_scenario_in_closed_loop():
    from nmpcb_controller.controller import MpcController
    from nmpcb_controller.ocp import MpcParams
    from nmpcb_evaluation.closed_loop import run_closed_loop
    from nmpcb_planner.dataset import EVALUATION_SEED_BASE
    from nmpcb_sim.generators import generate_line
    # The first evaluation line scenario: RDA once passed its goal aside and looped out of bounds.
    scenario = generate_line(EVALUATION_SEED_BASE)
    record = run_closed_loop(scenario, VEHICLE, MpcController(MpcParams(solver='ipopt'), VEHICLE),
                             closed_loop_planner(VEHICLE))
    assert record.outcome == 'goal_reached', record.outcome
    assert record.min_clearance > 0.3


def test_the_plan_starts_at_the_car_and_is_time_parametrised(planner):
    planner.reset()
    state = np.array([1.0, 2.0, 1.5, 0.2])
    plan = planner.plan(state, GOAL, [], 5.0)
    assert plan.plan.times[0] == pytest.approx(5.0)
    assert np.all(np.diff(plan.plan.times) > 0)
    np.testing.assert_allclose(plan.plan.poses[0], [1.0, 2.0, 0.2], atol=1e-6)
    assert np.allclose(plan.plan.poses[-1, :2], GOAL[:2], atol=1e-6)      # the tail ends at the goal
    assert plan.status == CONVERGED and plan.obstacles == 0


def test_a_failed_subproblem_returns_the_last_good_plan(planner):
    planner.reset()
    state = np.array([0.0, 0.0, 2.0, 0.0])
    obstacles = [Circle([8.0, 1.5], 1.0)]
    good = planner.plan(state, GOAL, obstacles, 0.0)
    assert not good.fallback
    planner.force_failure = True
    try:
        failed = planner.plan(good.states[1], GOAL, obstacles, 0.1)
    finally:
        planner.force_failure = False
    assert failed.status == FAILED and failed.fallback and 'forced' in failed.reason
    np.testing.assert_array_equal(failed.plan.times, good.plan.times)
    np.testing.assert_array_equal(failed.plan.poses, good.plan.poses)
    recovered = planner.plan(good.states[2], GOAL, obstacles, 0.2)
    assert not recovered.fallback


def test_a_failure_with_no_good_plan_holds_the_car(planner):
    planner.reset()
    plan = planner.plan(np.array([3.0, 4.0, 0.0, 1.0]), np.array([np.nan, 0.0, 0.0]), [], 2.0)
    assert plan.status == FAILED and plan.fallback
    np.testing.assert_allclose(plan.plan.poses, [[3.0, 4.0, 1.0]])
    assert plan.plan.speeds.tolist() == [0.0]


def test_a_plan_in_contact_is_never_returned(planner):
    planner.reset()
    inside = [ConvexPolygon.rectangle(1.0, 0.0, 2.0, 2.0)]        # overlaps the car at the start
    plan = planner.plan(np.array([0.0, 0.0, 0.0, 0.0]), GOAL, inside, 0.0)
    assert plan.status == FAILED and plan.reason == 'plan_in_contact'


def test_closed_loop_adapter_counts_statuses():
    adapter = closed_loop_planner(VEHICLE)
    reference = adapter.plan(np.array([0.0, 0.0, 0.0, 0.0]), GOAL, [], 0.0).plan
    assert len(reference.times) == len(reference.poses) == len(reference.speeds)
    assert adapter.statuses == {CONVERGED: 1}


def test_parameters_are_checked():
    with pytest.raises(ValueError):
        RdaParams(min_sd=1.0, max_sd=0.5)
    with pytest.raises(ValueError):
        RdaParams(qp_solver='cvxpy')
    assert math.isclose(RdaParams().dt, 0.1)


def test_the_yaml_lists_every_parameter_with_its_default():
    from dataclasses import fields
    from pathlib import Path

    import yaml

    from nmpcb_planner.rda_node import RdaNodeParams
    path = Path(__file__).resolve().parents[2] / 'config' / 'sim_paper.yaml'
    given = yaml.safe_load(path.read_text())['rda_planner']['ros__parameters']
    expected = {f.name: f.default for cls in (RdaNodeParams, RdaParams) for f in fields(cls)}
    assert set(given) == set(expected)
    for name, default in expected.items():
        if name != 'goal':
            assert given[name] == default, name
