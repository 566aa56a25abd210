"""The controller predicts moving obstacles: halfspaces that move along the horizon, checks at each pose's time."""
from dataclasses import replace

import numpy as np
import pytest

from nmpcb_common.geometry import ConvexPolygon
from nmpcb_common.scenario import parse_scenario
from nmpcb_common.tracks_cdr import ObstacleTracks
from nmpcb_common.vehicle import VehicleParams
from nmpcb_controller.controller import MpcController, ObstacleMotion
from nmpcb_controller.ocp import MpcParams
from nmpcb_evaluation.bench.tables import Setup, make_planner
from nmpcb_evaluation.closed_loop import SimulatedPerception, run_closed_loop
from nmpcb_evaluation.testing import HEAD_ON_WALKER

VEHICLE = VehicleParams()
PARAMS = MpcParams(solver='ipopt', deadline=1.0)
# A box 12 m ahead, walking towards the car at 1 m/s (or standing), and the straight way to it.
BOX = ConvexPolygon.rectangle(12.0, 3.0, 1.0, 1.0)
WALKING = np.array([[0.0, -1.0]])


def _reference(speed=3.0, dt=0.1):
    t = dt * np.arange(PARAMS.horizon + 1)
    return np.column_stack([speed * t, np.zeros_like(t), np.full_like(t, speed), np.zeros_like(t)])


def _solved_halfspaces(controller, motion):
    """Return the (A, b) the controller gives its OCP for the box, one step from a car at 3 m/s."""
    seen = {}
    problem = controller.problems[1]
    solve = problem.solve

    def spy(state, previous_input, reference, A, b, *rest):
        seen['A'], seen['b'] = A.copy(), b.copy()
        return solve(state, previous_input, reference, A, b, *rest)

    problem.solve = spy
    controller.step(np.array([0.0, 0.0, 3.0, 0.0]), _reference(), [BOX], now=0.0, ids=[7], motion=motion)
    return seen['A'][0], seen['b'][0]


def test_tracks_give_a_velocity_to_the_obstacles_of_moving_tracks_only():
    covariance = np.array([[[0.04, 0.0], [0.0, 0.09]], [[0.01, 0.0], [0.0, 0.01]]])
    tracks = ObstacleTracks(ids=np.array([3, 5]), positions=np.zeros((2, 2)),
                            velocities=np.array([[1.0, 0.5], [0.02, 0.0]]), covariances=covariance,
                            moving=np.array([True, False]))
    motion = ObstacleMotion.of_tracks(tracks, [5, 3, 9], time=2.0)
    # 5 is tracked but not moving, 9 not tracked: both static; 3 takes its track's, the spread of its worst axis.
    assert np.array_equal(motion.velocities, [[0.0, 0.0], [1.0, 0.5], [0.0, 0.0]])
    assert motion.spreads == pytest.approx([0.0, 0.3, 0.0])
    assert motion.time == 2.0


def test_the_pieces_of_one_walker_take_one_slot_as_their_hull():
    pieces = [ConvexPolygon.rectangle(12.0, 2.6, 0.3, 0.3), ConvexPolygon.rectangle(12.0, 3.0, 0.3, 0.3),
              ConvexPolygon.rectangle(12.0, 3.4, 0.3, 0.3)]
    row = dict(positions=np.array([[12.0, 3.0]] * 3), velocities=np.array([[0.0, -1.0]] * 3),
               covariances=np.tile(0.01 * np.eye(2), (3, 1, 1)), moving=np.ones(3, dtype=bool))
    motion = ObstacleMotion.of_tracks(ObstacleTracks(ids=np.array([4, 5, 6]), **row), [4, 5, 6, 9], 0.0)
    assert list(motion.objects) == [0, 0, 0, -1]
    controller = MpcController(PARAMS, VEHICLE)
    out = controller.step(np.array([0.0, 0.0, 3.0, 0.0]), _reference(), pieces + [BOX], now=0.0, ids=[4, 5, 6, 9],
                          motion=motion)
    assert out.obstacles == 2                       # the walker and the box
    hull = controller._packed.polygons[0]
    assert hull.signed_distance(np.array([[12.0, 2.45], [12.0, 3.55]])) == pytest.approx([0.0, 0.0], abs=1e-9)


def test_a_moving_obstacles_halfspaces_move_with_it_step_by_step_and_grow_with_its_uncertainty():
    controller = MpcController(PARAMS, VEHICLE)
    A, b = _solved_halfspaces(controller, ObstacleMotion(WALKING, np.array([0.1]), time=0.0))
    steps = PARAMS.dt * np.arange(PARAMS.cbf_horizon + 1)
    kept = [np.flatnonzero(np.all(np.isclose(BOX.A, a), axis=1))[0] for a in A]
    growth = np.minimum(PARAMS.prediction_margin_gain * 0.1 * steps, PARAMS.prediction_margin_cap)
    expected = BOX.b[kept] + (steps[:, None] * WALKING) @ BOX.A[kept].T + growth[:, None]
    assert np.allclose(b, expected)
    # The same box standing: one offset for every step, its own.
    A_still, b_still = _solved_halfspaces(MpcController(PARAMS, VEHICLE), None)
    assert np.array_equal(b_still, np.tile(b_still[0], (len(steps), 1)))
    assert np.array_equal(b_still[0], BOX.b[[np.flatnonzero(np.all(np.isclose(BOX.A, a), axis=1))[0]
                                             for a in A_still]])


def test_static_obstacles_with_zero_velocity_solve_exactly_as_without_motion():
    plain, still = MpcController(PARAMS, VEHICLE), MpcController(PARAMS, VEHICLE)
    state = np.array([0.0, 0.0, 3.0, 0.0])
    for k in range(5):
        a = plain.step(state, _reference(), [BOX], now=0.1 * k, ids=[7])
        b = still.step(state, _reference(), [BOX], now=0.1 * k, ids=[7],
                       motion=ObstacleMotion(np.zeros((1, 2)), np.zeros(1), 0.1 * k))
        assert (a.accel, a.steer, a.reason) == (b.accel, b.steer, b.reason)
        assert np.array_equal(a.horizon, b.horizon)
        state = a.horizon[1]


def test_with_prediction_off_a_moving_obstacle_is_where_it_was_seen():
    controller = MpcController(replace(PARAMS, predict_obstacles=False), VEHICLE)
    _, b = _solved_halfspaces(controller, ObstacleMotion(WALKING, np.array([0.1]), time=0.0))
    assert np.array_equal(b, np.tile(b[0], (len(b), 1)))


def test_every_pose_is_checked_against_where_the_walker_will_be_at_its_time():
    controller = MpcController(PARAMS, VEHICLE)
    walker = ConvexPolygon.rectangle(10.0, 5.0, 1.0, 1.0)
    controller._pack([walker], [1], ObstacleMotion(np.array([[0.0, -2.0]]), np.zeros(1), 0.0), now=0.0)
    pose = np.array([[9.0, 0.0, 0.0, 0.0]])
    checked = np.array([0])
    assert controller._clear(pose, np.array([0.0]), checked)          # it is 5 m away now
    assert not controller._clear(pose, np.array([2.5]), checked)      # and on the car in 2.5 s
    # A stop that ends at 1 s is clear of it; the car standing there is struck a second later.
    assert controller._clear(pose, np.array([1.0]), checked)
    assert not controller._clear(pose, np.array([1.0]), checked, stand=True)


@pytest.mark.slow
@pytest.mark.parametrize('perceived', [False, True], ids=['true velocities', 'perceived'])
def test_a_head_on_walker_makes_the_car_pass_or_yield_without_contact(perceived):
    setup = Setup.of('sim_paper')
    scenario = parse_scenario(HEAD_ON_WALKER, 'head_on_walker')
    perception = SimulatedPerception(setup.lidar, setup.perception, 0) if perceived else None
    record = run_closed_loop(scenario, setup.vehicle, MpcController(setup.mpc, setup.vehicle),
                             make_planner('neural_dubins', setup), sim_params=setup.sim, perception=perception)
    assert record.outcome == 'goal_reached'          # neither a collision nor struck while standing
    assert record.min_moving_clearance > setup.mpc.clearance_margin
