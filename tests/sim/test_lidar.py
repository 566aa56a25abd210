import numpy as np
import pytest

from nmpcb_common.geometry import Circle, ConvexPolygon
from nmpcb_sim.lidar import Lidar, LidarParams, _hit_circle, _hit_polygon, cast_rays


def test_rays_hit_hand_computed_ranges():
    box = ConvexPolygon([[4, -1], [6, -1], [6, 1], [4, 1]])
    circle = Circle([0, -5], 1.0)
    ranges = cast_rays(np.zeros(2), -np.pi / 2, np.pi / 16, 32, [box, circle])
    assert ranges[8] == pytest.approx(4.0)                          # 0 rad: the box face
    assert ranges[0] == pytest.approx(4.0)                          # -pi/2: the circle
    assert ranges[24] == np.inf                                     # pi: nothing
    assert ranges[9] == pytest.approx(4.0 / np.cos(np.pi / 16))     # slanted onto the face


def test_culling_by_angular_span_misses_no_hit():
    """Every beam of a dense scan agrees with a brute-force cast of that beam alone."""
    rng = np.random.default_rng(3)
    obstacles = [Circle(rng.uniform(-10, 10, 2), rng.uniform(0.3, 2)) for _ in range(6)]
    obstacles += [ConvexPolygon.rectangle(*rng.uniform(-10, 10, 2), 3.0, 0.2, rng.uniform(0, 3)) for _ in range(6)]
    first, increment, beams = -np.pi, 2 * np.pi / 720, 720
    origin = np.array([0.5, -0.2])
    ranges = cast_rays(origin, first, increment, beams, obstacles)
    angles = first + increment * np.arange(beams)
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    brute = np.min([_hit_circle(origin, directions, o) if isinstance(o, Circle)
                    else _hit_polygon(origin, directions, o) for o in obstacles], axis=0)
    assert np.isfinite(ranges).sum() > 100
    assert np.allclose(ranges, brute)


def test_scan_applies_mounting_pose_and_rep117_values():
    params = LidarParams(beams=4, fov=2 * np.pi, range_min=0.5, range_max=10.0, mount_x=1.0,
                         noise_std=0.0)
    lidar = Lidar(params)
    assert np.allclose(params.angles, [-np.pi, -np.pi / 2, 0, np.pi / 2])
    wall = ConvexPolygon([[5, -50], [6, -50], [6, 50], [5, 50]])
    near = Circle([1.0, 0.8], 0.5)   # 0.3 m to the laser's left: closer than range_min
    ranges = lidar.scan(np.array([0.0, 0.0, 0.0]), [wall, near])
    assert ranges[2] == pytest.approx(4.0)        # straight ahead, from x = 1 (mount)
    assert ranges[0] == np.inf                    # behind: nothing within range
    assert ranges[3] == -np.inf                   # too close
    assert ranges.dtype == np.float32


def test_noise_and_dropouts_are_seeded():
    params = LidarParams(beams=720, noise_std=0.05, dropout_prob=0.1, range_max=30.0)
    box = [ConvexPolygon([[-8, -8], [8, -8], [8, 8], [-8, 8]])]
    exact = Lidar(LidarParams(beams=720, noise_std=0.0)).scan(np.zeros(3), box)
    a = Lidar(params, np.random.default_rng(1)).scan(np.zeros(3), box)
    b = Lidar(params, np.random.default_rng(1)).scan(np.zeros(3), box)
    assert np.array_equal(a, b, equal_nan=True)
    assert 0.05 < np.mean(np.isnan(a)) < 0.15
    valid = ~np.isnan(a)
    assert np.std(a[valid] - exact[valid]) == pytest.approx(0.05, rel=0.2)
