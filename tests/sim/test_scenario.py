import numpy as np
import pytest

from nmpcb_common.geometry import Circle, ConvexPolygon, clearance
from nmpcb_common.scenario import ScenarioError
from nmpcb_common.vehicle import VehicleParams
from nmpcb_sim.generators import (
    FAMILIES,
    STATIC_FAMILIES,
    GeneratorParams,
    generate_dense,
    generate_gap,
    generate_line,
    generate_line_large,
    generate_reverse_start,
    generate_square,
    generate_trap,
    load_scenario,
    make_scenario,
    solvable,
)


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


# --- the harder families ------------------------------------------------------------------

def _gap_between(a, b) -> float:
    from nmpcb_common.geometry import polygon_distance
    if isinstance(a, Circle) and isinstance(b, Circle):
        return float(np.hypot(*(a.center - b.center)) - a.radius - b.radius)
    polygon, other = (a, b) if not isinstance(a, Circle) else (b, a)
    return polygon_distance(polygon, other)


# The families with walkers: tests/sim/test_walkers.py (their static worlds are the line's and the square's).
@pytest.mark.parametrize('family', sorted(STATIC_FAMILIES))
def test_every_family_is_seeded_reproducible_and_solvable(family):
    generate = FAMILIES[family]
    for seed in range(8):
        s = generate(seed)
        assert solvable(s, GeneratorParams()), (family, seed)
        assert s.name == f'{family}_{seed}'
        car = VehicleParams()
        assert clearance(car.footprint(*s.start), s.obstacles) > 1.0
        assert clearance(car.footprint(*s.goal), s.obstacles) > 1.0
    a, b = generate(5), generate(5)
    assert np.array_equal(a.start, b.start) and np.array_equal(a.goal, b.goal)
    assert [o.centroid.tolist() for o in a.obstacles] == [o.centroid.tolist() for o in b.obstacles]
    assert [o.centroid.tolist() for o in generate(6).obstacles] != [o.centroid.tolist() for o in a.obstacles]


def test_an_unsolvable_world_is_told_apart():
    from nmpcb_common.scenario import Scenario
    wall = ConvexPolygon.rectangle(20.0, 0.0, 1.0, 30.0)       # from bound to bound
    s = Scenario('walled', np.array([0.0, 0.0, 0.0]), np.array([40.0, 0.0, 0.0]), [wall],
                 bounds=np.array([-10.0, -15.0, 50.0, 15.0]))
    assert not solvable(s, GeneratorParams())


def test_gaps_are_passable_by_the_extra_or_blocked():
    p = GeneratorParams()
    clear = p.footprint_width + 2 * p.margin
    widths = []
    for seed in range(30):
        left, right = generate_gap(seed).obstacles
        widths.append(_gap_between(left, right) - clear)
    widths = np.array(widths)
    passable, blocked = widths[widths > 0], widths[widths < 0]
    assert len(passable) and len(blocked)
    assert np.all((passable >= p.gap_extra_min - 1e-9) & (passable <= p.gap_extra_max + 1e-9))
    assert np.all(blocked <= -p.gap_extra_min + 1e-9)


def test_the_trap_opens_towards_the_start_across_the_way():
    way = np.column_stack([np.linspace(0, 40, 400), np.zeros(400)])
    for seed in range(10):
        left, right, back = generate_trap(seed).obstacles
        assert np.any(back.signed_distance(way) <= 0), seed               # the way runs into the back wall
        assert left.centroid[1] > 0 > right.centroid[1], seed             # between the side walls
        assert back.centroid[0] > max(left.centroid[0], right.centroid[0]), seed   # open towards the start


def test_reverse_starts_point_away_from_the_goal():
    for seed in range(10):
        s = generate_reverse_start(seed)
        bearing = np.arctan2(*(s.goal[:2] - s.start[:2])[::-1])
        off = abs(np.degrees(np.angle(np.exp(1j * (s.start[2] - bearing)))))
        assert 90 - 1e-6 <= off <= 180, seed


def test_line_large_and_dense_have_their_sizes():
    p = GeneratorParams()
    large = [o for seed in range(10) for o in generate_line_large(seed).obstacles]
    assert all(p.min_radius - 1e-9 <= o.bounding_radius <= p.max_radius + 1e-9 for o in large)
    lateral = [abs(o.centroid[1]) for o in large]
    assert max(lateral) <= p.large_lateral_offset + 1e-9
    assert max(lateral) > p.line_lateral_offset + 0.75                    # beyond the line family's reach
    for seed in range(10):
        assert p.dense_min_obstacles <= len(generate_dense(seed).obstacles) <= p.dense_max_obstacles


def test_generator_parameters_are_documented():
    from nmpcb_common.params import parameter_infos
    assert all(info.doc for info in parameter_infos(GeneratorParams))
