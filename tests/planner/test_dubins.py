import numpy as np
import pytest

from nmpcb_common.plan import time_parametrize
from nmpcb_planner.dubins import (
    WORDS,
    DubinsPath,
    candidate_paths,
    dubins_poses,
    shortest_path,
    turn_and_straight,
    turn_nearest,
)


def _pose_error(a, b):
    return max(abs(a[0] - b[0]), abs(a[1] - b[1]),
               abs((a[2] - b[2] + np.pi) % (2 * np.pi) - np.pi))


@pytest.mark.parametrize('start, goal, radius, length, word', [
    ([0, 0, 0], [10, 0, 0], 1.0, 10.0, None),                          # straight ahead
    ([0, 0, 0], [0, 4, np.pi], 1.0, np.pi + 2.0, 'LSL'),              # quarter, 2 m, quarter
    ([0, 0, np.pi / 2], [2, 0, -np.pi / 2], 1.0, np.pi, None),         # one right half circle
    ([0, 0, 0], [0, 6, np.pi], 3.0, 3 * np.pi, None),                  # one left half circle
    ([1, 2, 0.3], [1, 2, 0.3], 2.0, 0.0, None),                        # already there
])
def test_known_lengths(start, goal, radius, length, word):
    path = shortest_path(start, goal, radius)
    assert path.length == pytest.approx(length, abs=1e-9)
    if word:
        assert path.word == word


def test_every_word_ends_at_the_goal():
    rng = np.random.default_rng(1)
    seen = set()
    for _ in range(500):
        start, goal = rng.uniform(-5, 5, 3), rng.uniform(-5, 5, 3)
        radius = rng.uniform(0.3, 3.0)
        for path in candidate_paths(start, goal, radius):
            seen.add(path.word)
            assert _pose_error(path.poses_at([path.length])[0], goal) < 1e-6
            assert _pose_error(path.poses_at([0.0])[0], start) < 1e-12
    assert seen == set(WORDS)


def test_mirror_and_reverse_symmetry():
    rng = np.random.default_rng(2)
    swap = str.maketrans('LR', 'RL')
    for _ in range(200):
        start, goal = rng.uniform(-6, 6, 3), rng.uniform(-6, 6, 3)
        radius = rng.uniform(0.5, 2.0)
        path = shortest_path(start, goal, radius)
        mirrored = shortest_path(start * [1, -1, -1], goal * [1, -1, -1], radius)
        assert mirrored.length == pytest.approx(path.length, abs=1e-9)
        if len({round(p.length, 9) for p in candidate_paths(start, goal, radius)}) == len(
                candidate_paths(start, goal, radius)):
            assert mirrored.word == path.word.translate(swap)
        # Driving the path backwards: from the goal facing back to the start facing back.
        backwards = shortest_path(goal + [0, 0, np.pi], start + [0, 0, np.pi], radius)
        assert backwards.length == pytest.approx(path.length, abs=1e-9)


def test_shortest_is_no_longer_than_any_candidate_and_the_straight_line():
    rng = np.random.default_rng(3)
    for _ in range(200):
        start, goal = rng.uniform(-6, 6, 3), rng.uniform(-6, 6, 3)
        path = shortest_path(start, goal, 1.0)
        assert all(path.length <= p.length + 1e-12 for p in candidate_paths(start, goal, 1.0))
        assert path.length >= np.hypot(*(goal[:2] - start[:2])) - 1e-9


def test_sampling_is_uniform_in_arc_length_and_curvature_bounded():
    radius, step = 2.0, 0.1
    poses, s = dubins_poses([0, 0, 0], [3, 5, -2.0], radius, step)
    assert s[0] == 0.0 and s[-1] == pytest.approx(shortest_path([0, 0, 0], [3, 5, -2.0], radius).length)
    assert np.allclose(np.diff(s)[:-1], step)
    chord = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    assert np.all(chord <= np.diff(s) + 1e-9)               # chords never beat the arc
    turn = np.abs(np.diff(np.unwrap(poses[:, 2])))
    assert np.all(turn <= np.diff(s) / radius + 1e-9)       # never sharper than the radius
    assert _pose_error(poses[-1], [3, 5, -2.0]) < 1e-6


def test_time_parametrisation_cruises_then_stops_at_the_end():
    s = np.linspace(0.0, 20.0, 201)
    times, speeds = time_parametrize(s, speed=2.0, decel=1.0, t0=5.0)
    assert times[0] == 5.0 and np.all(np.diff(times) > 0)
    assert speeds[0] == 2.0 and speeds[-1] == 0.0
    assert np.all(np.diff(speeds) <= 1e-12)
    # Cruise for 18 m at 2 m/s (9 s), then brake over the last 2 m (2 s at 1 m/s^2).
    assert times[np.searchsorted(s, 10.0)] - 5.0 == pytest.approx(5.0)
    assert 10.5 < times[-1] - 5.0 < 11.5
    with pytest.raises(ValueError):
        time_parametrize(s, speed=0.0)


def test_turn_and_straight_reaches_the_point_as_the_shortest_way_to_it():
    rng = np.random.default_rng(3)
    outside = 0
    for _ in range(300):
        start, point, radius = rng.uniform(-10, 10, 3), rng.uniform(-10, 10, 2), rng.uniform(0.5, 4.0)
        path = turn_and_straight(start, point, radius)
        end = path.poses_at(np.array([path.length]))[0]
        assert np.hypot(*(end[:2] - point)) < 1e-6
        assert path.segments[2] == 0.0 and path.word in ('LSL', 'RSR')
        normal = np.array([-np.sin(start[2]), np.cos(start[2])])
        centres = [start[:2] + radius * normal, start[:2] - radius * normal]
        if min(np.hypot(*(point - c)) for c in centres) > radius:
            outside += 1
            # No Dubins path into the point, at any heading, is shorter.
            headings = np.linspace(-np.pi, np.pi, 72, endpoint=False)
            assert path.length <= min(shortest_path(start, [*point, h], radius).length for h in headings) + 1e-6
    assert outside > 200


def test_turn_and_straight_beside_the_car_turns_the_other_way():
    # Inside the left turning circle: the left turn cannot reach it, the right turn goes round.
    path = turn_and_straight([0.0, 0.0, 0.0], [0.5, 0.5], 2.0)
    assert path.word == 'RSR' and path.segments[0] > np.pi * 2.0
    assert turn_and_straight([0.0, 0.0, 0.0], [5.0, 0.0], 2.0).length == pytest.approx(5.0)



def test_turn_nearest_ends_on_a_turning_circle_where_it_passes_nearest_the_point():
    rng = np.random.default_rng(5)
    for _ in range(200):
        start, point, radius = rng.uniform(-10, 10, 3), rng.uniform(-10, 10, 2), rng.uniform(0.5, 4.0)
        path, miss = turn_nearest(start, point, radius)
        assert path.segments[1:] == (0.0, 0.0) and 0.0 <= path.length < 2 * np.pi * radius
        poses = path.poses_at(np.linspace(0.0, path.length, 400))
        end = poses[-1]
        assert np.hypot(*(end[:2] - point)) == pytest.approx(miss, abs=1e-6)
        # No pose of the turn comes nearer the point, and the other turn's circle passes no nearer.
        assert np.hypot(*(poses[:, :2] - point).T).min() >= miss - 1e-3 * radius
        normal = np.array([-np.sin(start[2]), np.cos(start[2])])
        assert miss == pytest.approx(min(abs(np.hypot(*(point - start[:2] - side * radius * normal)) - radius)
                                         for side in (1.0, -1.0)))


def test_turn_nearest_to_a_point_inside_the_left_circle_turns_left_to_it():
    # Car at the origin facing +x, radius 2: (2, 2.3) lies 0.02 m outside the left circle's rim at (2, 2).
    path, miss = turn_nearest([0.0, 0.0, 0.0], [2.0, 2.3], 2.0)
    assert path.word == 'LSL' and miss == pytest.approx(np.hypot(2.0, 0.3) - 2.0)
    assert path.length == pytest.approx(2.0 * (np.pi / 2 + np.arctan2(0.3, 2.0)))


@pytest.mark.parametrize('word, segments, back', [
    ('LSL', (np.pi / 2, 1.0, np.pi / 2), 0.0),          # one way round: no turning back
    ('LSR', (np.pi / 2, 1.0, np.pi / 2), np.pi),        # out and back to the same heading
    ('RSR', (2 * np.pi, 1.0, 0.3), 2 * np.pi),          # once round a circle first
    ('RLR', (0.5, 1.0, 0.0), 1.0),                      # the middle arc undoes the first
])
def test_turning_back_is_the_turning_beyond_the_net_heading_change(word, segments, back):
    radius = 2.0         # arcs given in rad, the straight in m
    path = DubinsPath(np.zeros(3), radius, word, tuple(v if w == 'S' else v * radius for w, v in zip(word, segments)))
    assert path.turning_back == pytest.approx(back, abs=1e-9)
    poses, _ = path.sample(0.01)
    heading = np.unwrap(poses[:, 2])
    net = np.angle(np.exp(1j * (heading[-1] - heading[0])))
    assert np.sum(np.abs(np.diff(heading))) - abs(net) == pytest.approx(back, abs=0.02)
