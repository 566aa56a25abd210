"""Walkers in the simulator: where the LiDAR sees them, who touched whom, their YAML, their families."""
import numpy as np
import pytest

from nmpcb_common.geometry import Circle, ConvexPolygon
from nmpcb_common.moving import MovingObstacle
from nmpcb_common.scenario import Scenario, ScenarioError, parse_scenario
from nmpcb_common.vehicle import VehicleParams
from nmpcb_sim.generators import (
    FAMILIES,
    STATIC_FAMILIES,
    GeneratorParams,
    generate_crossing,
    generate_square,
    generate_square_dynamic,
)
from nmpcb_sim.lidar import Lidar, LidarParams
from nmpcb_sim.world import Outcome, Simulator

CAR = VehicleParams()


def field_with(moving, obstacles=()):
    return Scenario('walkers', start=np.zeros(3), goal=np.array([100.0, 0.0, 0.0]), obstacles=list(obstacles),
                    bounds=np.array([-200, -200, 200, 200]), time_limit=60.0, moving_obstacles=list(moving))


def drive(sim, speed, duration, period=0.1):
    for _ in range(int(round(duration / period))):
        sim.command(speed, 0.0)
        sim.step(period)
        if sim.outcome is not Outcome.RUNNING:
            return


def test_walkers_wait_for_the_run_to_start_then_walk_on_its_clock():
    walker = MovingObstacle(Circle([10.0, 8.0], 0.5), velocity=[0.0, -1.0], delay=1.0)
    sim = Simulator(field_with([walker]), CAR)
    sim.command(0.0, 0.0)
    sim.step(5.0)                      # the stack holds the car: the run has not begun
    assert np.allclose(sim.moving_obstacles[0].center, [10.0, 8.0])
    drive(sim, 1.0, 3.0)
    assert sim.run_time == pytest.approx(3.0, abs=0.01)
    assert np.allclose(sim.moving_obstacles[0].center, [10.0, 6.0], atol=0.02)
    assert sim.obstacles[-1].center[1] == pytest.approx(6.0, abs=0.02)


def test_the_lidar_sees_a_walker_where_it_is_at_the_scan():
    walker = MovingObstacle(Circle([8.0, -5.0], 0.5), path=[[8.0, 5.0]], speed=1.0)
    sim = Simulator(field_with([walker]), CAR)
    lidar = Lidar(LidarParams(noise_std=0.0, beams=720))
    ahead = np.argmin(np.abs(LidarParams(beams=720).angles))
    sim.command(0.01, 0.0)             # a command to move starts the run's clock (the car hardly moves)
    sim.step(1.0)
    first = lidar.scan(sim.state[[0, 1, 3]], sim.obstacles)
    assert not np.isfinite(first[ahead])                                   # still 4 m to the side
    drive(sim, 0.01, 4.0)                                                  # t = 5 s: it is across the car's bow
    second = lidar.scan(sim.state[[0, 1, 3]], sim.obstacles)
    assert second[ahead] == pytest.approx(8.0 - 0.5 - sim.state[0], abs=0.01)


def test_a_walker_walking_into_a_stopped_car_is_told_apart_from_a_car_driving_into_one():
    # The car stands; a walker comes from the side into it.
    walker = MovingObstacle(Circle([1.5, 6.0], 0.4), velocity=[0.0, -1.0])
    sim = Simulator(field_with([walker]), CAR)
    sim.command(0.01, 0.0)
    sim.step(0.5)
    drive(sim, 0.0, 10.0)
    assert sim.outcome is Outcome.STRUCK_WHILE_STOPPED
    assert sim.min_moving_clearance == 0.0 and sim.min_clearance == 0.0
    # The car drives into a walker that stands (it has not started yet).
    walker = MovingObstacle(Circle([12.0, 0.0], 0.4), velocity=[0.0, 1.0], delay=60.0)
    sim = Simulator(field_with([walker]), CAR)
    drive(sim, 3.0, 10.0)
    assert sim.outcome is Outcome.COLLISION and sim.state[2] == 0.0
    # Once ended, the car stays where it is.
    where = sim.state.copy()
    sim.step(1.0)
    assert np.array_equal(sim.state, where)


def test_a_walker_that_passes_is_no_contact_and_its_clearance_is_reported_apart():
    walker = MovingObstacle(ConvexPolygon.rectangle(20.0, -8.0, 1.0, 1.0), path=[[20.0, 8.0]], speed=1.0,
                            at_end='reverse')
    rock = Circle([40.0, 6.0], 1.0)
    sim = Simulator(field_with([walker], [rock]), CAR)
    drive(sim, 1.0, 5.0)               # the car is far behind when the walker crosses
    assert sim.outcome is Outcome.RUNNING
    assert 0.0 < sim.min_moving_clearance < np.inf and sim.min_clearance <= sim.min_moving_clearance


def test_a_static_scenario_has_its_own_obstacle_list_and_no_walker_clearance():
    scenario = generate_square(3)
    sim = Simulator(scenario, CAR)
    drive(sim, 2.0, 2.0)
    assert sim.obstacles is scenario.obstacles and sim.moving_obstacles == []
    assert sim.min_moving_clearance == np.inf


def test_moving_obstacles_go_through_yaml_and_back():
    scenario = generate_crossing(4)
    again = parse_scenario(_yaml(scenario), 'again')
    assert len(again.moving_obstacles) == len(scenario.moving_obstacles)
    for a, b in zip(scenario.moving_obstacles, again.moving_obstacles):
        for t in (0.0, 3.0, 11.0, 40.0):
            assert np.allclose(a.at(t).centroid, b.at(t).centroid)
        assert (a.at_end, a.delay, type(a.shape)) == (b.at_end, b.delay, type(b.shape))
    assert 'moving_obstacles' not in generate_square(4).to_dict()      # a static file is as it always was


def _yaml(scenario):
    import yaml
    return yaml.safe_dump(scenario.to_dict(), sort_keys=False)


@pytest.mark.parametrize('entry, problem', [
    ('{type: circle, center: [1, 2], radius: 0.5}', 'either velocity or path'),
    ('{type: circle, center: [1, 2], radius: 0.5, path: [[3, 2]]}', 'speed'),
    ('{type: circle, center: [1, 2], radius: 0.5, path: [[3, 2]], speed: 1, at_end: bounce}', 'at_end'),
    ('{type: circle, center: [1, 2], radius: 0.5, velocity: [1, 0], delay: -2}', 'delay'),
    ('{type: circle, center: [1, 2], radius: 0.5, velocity: [1, 0], sped: 3}', 'sped'),
])
def test_a_moving_obstacle_the_file_gets_wrong_is_named(entry, problem):
    text = f'start: [0, 0, 0]\ngoal: [10, 0, 0]\nmoving_obstacles:\n  - {entry}\n'
    with pytest.raises(ScenarioError, match=problem) as err:
        parse_scenario(text, 'walkers.yaml')
    assert 'moving_obstacles[0]' in str(err.value)


def _course(walker, step=0.02, until=120.0):
    """Return the times and where the walker's reference point is then (rows)."""
    t = np.arange(0.0, until, step)
    return t, walker.reference + np.array([walker.offset(ti) for ti in t])


@pytest.mark.parametrize('family', ['crossing', 'square_dynamic'])
def test_walker_families_are_seeded_and_their_walkers_meet_a_car_at_its_nominal_speed(family):
    generate, params = FAMILIES[family], GeneratorParams()
    fewest, most = ((params.crossing_min_walkers, params.crossing_max_walkers) if family == 'crossing'
                    else (params.dynamic_min_walkers, params.dynamic_max_walkers))
    counts = set()
    for seed in range(8):
        s = generate(seed)
        assert s.name == f'{family}_{seed}'
        counts.add(len(s.moving_obstacles))
        assert fewest <= len(s.moving_obstacles) <= most
        way = s.goal[:2] - s.start[:2]
        length = np.hypot(*way)
        way /= length
        for walker in s.moving_obstacles:
            t, where = _course(walker)
            along, side = (where - s.start[:2]) @ way, (where - s.start[:2]) @ np.array([-way[1], way[0]])
            first = np.flatnonzero(np.sign(side[1:]) != np.sign(side[:-1]))[0]
            # It crosses the straight way between start and goal, just when a car at its nominal speed gets there.
            assert 0.25 * length < along[first] < 0.85 * length
            # (to the 0.02 s of the sampling: the car drives 0.06 m in it)
            assert abs(along[first] - params.car_speed * t[first]) < 0.1, (seed, t[first])
            # It never comes near the start or the goal, and stands off the way at first.
            for pose in (s.start, s.goal):
                gap = np.hypot(*(where - pose[:2]).T) - walker.shape.bounding_radius
                assert gap.min() > params.endpoint_clearance - 1e-6
            assert abs(side[0]) > params.footprint_width / 2 + walker.shape.bounding_radius
    assert len(counts) > 1
    a, b = generate(5), generate(5)
    assert [m.at(7.0).centroid.tolist() for m in a.moving_obstacles] == \
        [m.at(7.0).centroid.tolist() for m in b.moving_obstacles]
    assert [m.at(7.0).centroid.tolist() for m in generate(6).moving_obstacles] != \
        [m.at(7.0).centroid.tolist() for m in a.moving_obstacles]


def test_square_dynamic_is_the_square_of_its_seed_plus_walkers():
    for seed in range(3):
        square, dynamic = generate_square(seed), generate_square_dynamic(seed)
        assert np.array_equal(square.start, dynamic.start) and np.array_equal(square.goal, dynamic.goal)
        assert [o.centroid.tolist() for o in square.obstacles] == [o.centroid.tolist() for o in dynamic.obstacles]
        assert square.moving_obstacles == [] and dynamic.moving_obstacles


def test_the_static_families_have_no_walkers():
    assert 'crossing' not in STATIC_FAMILIES and 'square' in STATIC_FAMILIES
    assert all(FAMILIES[name](0).moving_obstacles == [] for name in STATIC_FAMILIES)


@pytest.mark.slow
def test_bench_tables_takes_the_crossing_family_and_reports_the_walkers_apart(tmp_path, capsys):
    import json

    from nmpcb_bringup import cli
    rows = tmp_path / 'rows.json'
    assert cli.main(['bench', 'tables', '--families', 'crossing', '--runs', '1', '--pairs', 'dubins+mdd1',
                     '--json', str(rows)]) == 0
    assert '**crossing scenarios**' in capsys.readouterr().out
    row, = json.loads(rows.read_text())
    # Whatever the outcome (the stack does not predict motion yet), the run ends and is counted.
    assert row['scenario'] == 'crossing' and row['runs'] == 1
    assert row['moving_min_clearance_m'] is not None and row['struck_while_stopped'] in (0, 1)
