"""Moving obstacles: where each is at time t, and the clearance of a rectangle to them as they move."""
import numpy as np
import pytest

from nmpcb_common.geometry import Circle, ConvexPolygon
from nmpcb_common.moving import MovingObstacle
from nmpcb_common.obstacles import MovingRectangleClearance, RectangleClearance

DISC = Circle([0.0, 0.0], 0.5)


def test_a_constant_velocity_stands_for_its_delay_then_goes_straight_on():
    walker = MovingObstacle(DISC, velocity=[1.0, -0.5], delay=2.0)
    assert np.allclose(walker.offset(0.0), [0.0, 0.0]) and np.allclose(walker.offset(2.0), [0.0, 0.0])
    assert np.allclose(walker.offset(6.0), [4.0, -2.0])
    assert np.allclose(walker.at(6.0).center, [4.0, -2.0]) and walker.at(6.0).radius == 0.5


@pytest.mark.parametrize('at_end, expected', [
    ('stop', {1.0: [1.0, 0.0], 3.0: [2.0, 1.0], 10.0: [2.0, 2.0]}),
    # The loop goes straight back to the start (2.83 m) and round again (6.83 m round).
    ('loop', {1.0: [1.0, 0.0], 4.0 + np.sqrt(8) / 2: [1.0, 1.0], 4.0 + np.sqrt(8) + 1.0: [1.0, 0.0]}),
    # Ping-pong: out in 4 s, back by 8 s, out again.
    ('reverse', {3.0: [2.0, 1.0], 5.0: [2.0, 1.0], 7.0: [1.0, 0.0], 9.0: [1.0, 0.0]}),
])
def test_a_path_is_walked_at_its_speed_then_stopped_looped_or_reversed(at_end, expected):
    walker = MovingObstacle(DISC, path=[[2.0, 0.0], [2.0, 2.0]], speed=1.0, at_end=at_end)
    for t, position in expected.items():
        assert np.allclose(walker.offset(t), position), (at_end, t, walker.offset(t))


def test_a_polygon_walks_with_its_vertex_mean_along_the_path():
    box = ConvexPolygon.rectangle(5.0, 5.0, 2.0, 1.0)
    walker = MovingObstacle(box, path=[[8.0, 5.0]], speed=0.5, delay=1.0)
    moved = walker.at(5.0)
    assert np.allclose(moved.centroid, [7.0, 5.0])
    assert np.allclose(moved.vertices - box.vertices, [2.0, 0.0])
    assert np.allclose(moved.signed_distance([[7.0, 5.0], [9.0, 5.0]]), [-0.5, 1.0])


@pytest.mark.parametrize('kwargs', [
    {}, {'velocity': [1.0, 0.0], 'path': [[1.0, 0.0]], 'speed': 1.0},          # neither, both
    {'path': [[1.0, 0.0]], 'speed': 0.0}, {'path': [[0.0, 0.0]], 'speed': 1.0},   # no speed, nowhere to go
    {'path': [[1.0, 0.0]], 'speed': 1.0, 'at_end': 'bounce'}, {'velocity': [1.0, 0.0], 'delay': -1.0},
])
def test_a_motion_that_cannot_be_walked_is_refused(kwargs):
    with pytest.raises(ValueError):
        MovingObstacle(DISC, **kwargs)


def test_the_moving_clearance_is_that_of_the_obstacles_moved():
    shapes = [Circle([3.0, 0.0], 0.5), ConvexPolygon.rectangle(0.0, 4.0, 1.0, 1.0, 0.3), Circle([-4.0, 1.0], 1.0)]
    moving = MovingRectangleClearance(shapes)
    rng = np.random.default_rng(0)
    for _ in range(50):
        offsets = rng.uniform(-3.0, 3.0, (3, 2))
        centre, yaw = rng.uniform(-1.0, 1.0, 2), rng.uniform(-np.pi, np.pi)
        moved = RectangleClearance([s.translated(d) for s, d in zip(shapes, offsets)])
        exact = moved(centre, yaw, 2.0, 1.0)
        assert moving(centre, yaw, 2.0, 1.0, offsets) == pytest.approx(exact, abs=1e-9)
        # Exact up to `within`; beyond it, only more than `within`.
        within = rng.uniform(0.0, 3.0)
        bounded = moving(centre, yaw, 2.0, 1.0, offsets, within)
        assert bounded == pytest.approx(exact, abs=1e-9) if exact <= within else bounded > within
