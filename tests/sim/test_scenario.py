import numpy as np
import pytest

from nmpcb_common.geometry import Circle, clearance
from nmpcb_common.scenario import ScenarioError
from nmpcb_common.vehicle import VehicleParams
from nmpcb_sim.generators import GeneratorParams, generate_line, generate_square, load_scenario, make_scenario


def test_embedded_default_scenarios_load():
    for name in ('default', 'default_small'):
        s = load_scenario(name)
        assert len(s.obstacles) == 5
        assert any(isinstance(o, Circle) for o in s.obstacles)


@pytest.mark.parametrize('generator', [generate_square, generate_line])
def test_generators_are_seeded_and_keep_start_and_goal_free(generator):
    car = VehicleParams()
    for seed in range(50):
        s = generator(seed)
        assert 4 <= len(s.obstacles) <= 6
        assert clearance(car.footprint(*s.start), s.obstacles) > 1.0
        assert clearance(car.footprint(*s.goal), s.obstacles) > 1.0
    a, b = generator(7), generator(7)
    assert np.allclose(a.start, b.start) and len(a.obstacles) == len(b.obstacles)
    assert all(np.allclose(x.centroid, y.centroid) for x, y in zip(a.obstacles, b.obstacles))


def test_square_has_corner_start_and_goal_and_scales():
    s = generate_square(3)
    assert np.all(s.start[:2] <= 8) and np.all(s.goal[:2] >= 42)
    small = generate_square(3, GeneratorParams(scale=0.1))
    assert np.allclose(small.start[:2], s.start[:2] * 0.1)


def test_line_obstacles_sit_on_the_line():
    s = generate_line(5)
    ys = [o.centroid[1] for o in s.obstacles]
    assert max(abs(y) for y in ys) < 3.0
    assert s.goal[0] == pytest.approx(40.0)


def test_round_trip_through_yaml(tmp_path):
    s = make_scenario('square', seed=11)
    path = tmp_path / 's.yaml'
    s.dump(path)
    back = load_scenario(str(path))
    assert np.allclose(back.start, s.start)
    assert [type(o) for o in back.obstacles] == [type(o) for o in s.obstacles]


@pytest.mark.parametrize('text, field', [
    ('start: [0, 0]\ngoal: [1, 1, 0]', "'start'"),
    ('start: [0, 0, 0]\ngoal: [1, 1, 0]\nobstacles:\n  - {type: circle, center: [1, 1], radius: -2}',
     "'obstacles[0].radius'"),
    ('start: [0, 0, 0]\ngoal: [1, 1, 0]\nobstacles:\n'
     '  - {type: polygon, vertices: [[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]]}',
     "'obstacles[0]'"),
    ('start: [0, 0, 0]\ngoal: [1, 1, 0]\nspeed: 3', 'unknown field'),
    ('start: [0, 0, 0]\n', "'goal'"),
    ('start: [0, 0, 0]\ngoal: [1, 1, 0]\nbounds: [0, 0, -1, 5]', "'bounds'"),
    ('start: [0, 0, 0\n', 'not valid YAML'),
])
def test_malformed_files_name_the_file_the_field_and_the_problem(tmp_path, text, field):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(str(path))
    assert str(path) in str(err.value)
    assert field in str(err.value)


def test_missing_file_and_unknown_name():
    with pytest.raises(ScenarioError, match='cannot read'):
        load_scenario('/nonexistent/x.yaml')
    with pytest.raises(ScenarioError, match='no such scenario'):
        load_scenario('no_such_embedded')
