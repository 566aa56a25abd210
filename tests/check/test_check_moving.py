"""The offline check against walkers: judged where they were at the track's times, contacts told apart."""
import numpy as np
import pytest

from nmpcb_bag.check import RunRecord, check_run, vehicle_from_config
from nmpcb_common.config import config_path
from nmpcb_common.geometry import Circle
from nmpcb_common.moving import MovingObstacle
from nmpcb_common.obstacles import RectangleClearance

CAR = vehicle_from_config(config_path('sim_paper'))


def run_with_walker(walker: MovingObstacle, speed: float, until: float, sets_rate: float = 10.0) -> RunRecord:
    """Return a straight drive at `speed` (50 Hz true track), the walker recorded as the sim does with each scan."""
    t = np.arange(0.0, until, 1.0 / 50)
    track = np.column_stack([t, speed * t, np.zeros_like(t), np.zeros_like(t), np.full_like(t, speed)])
    tc = np.arange(0.0, until, 0.1)
    commands = np.column_stack([tc, np.full_like(tc, speed), np.zeros_like(tc)])
    sets = [(ts, [(0, walker.at(ts).as_polygon(16))]) for ts in np.arange(0.0, until, 1.0 / sets_rate)]
    return RunRecord(odom=track, true_odom=track, commands=commands, goal=np.array([100.0, 0.0, 0.0]),
                     moving=sets)


def test_a_walker_that_passes_ahead_is_judged_where_it_was_between_its_recordings():
    walker = MovingObstacle(Circle([20.0, -8.0], 0.5), velocity=[0.0, 1.5])
    record = run_with_walker(walker, speed=2.0, until=9.0)
    result = check_run(record, CAR)
    assert not result['collision'] and not result['struck_while_stopped']
    # The least clearance along the track, with the walker exactly where it was at each sample.
    exact = min(RectangleClearance([walker.at(t).as_polygon(16)])(CAR.footprint_centre(x, 0.0, 0.0), 0.0,
                                                                    CAR.length, CAR.width)
                for t, x in record.true_odom[:, :2])
    assert result['moving_min_clearance_m'] == pytest.approx(exact, abs=1e-6)
    assert result['min_clearance_m'] == result['moving_min_clearance_m']


def test_a_car_that_drives_into_a_walker_collides():
    walker = MovingObstacle(Circle([12.0, 0.0], 0.5), velocity=[0.0, 1.0], delay=100.0)
    result = check_run(run_with_walker(walker, speed=2.0, until=8.0), CAR)
    assert result['collision'] and not result['struck_while_stopped']
    assert result['moving_min_clearance_m'] == 0.0
    assert any(f.startswith('collision') and 'moving' in f for f in result['failures'])


def test_a_walker_that_walks_into_the_standing_car_is_reported_apart():
    walker = MovingObstacle(Circle([1.5, 5.0], 0.4), velocity=[0.0, -1.0])
    result = check_run(run_with_walker(walker, speed=0.0, until=6.0), CAR)
    assert result['struck_while_stopped'] and not result['collision'] and not result['passed']
    assert 3.0 < result['first_struck_s'] < 4.0
    assert any('struck while stopped' in f for f in result['failures'])


def test_a_run_without_walkers_reports_none():
    record = run_with_walker(MovingObstacle(Circle([0.0, 50.0], 0.5), velocity=[0.0, 1.0]), 2.0, 5.0)
    record.moving = []
    result = check_run(record, CAR)
    assert result['moving_min_clearance_m'] is None and result['struck_while_stopped'] is False
