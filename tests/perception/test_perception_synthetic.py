"""Perception on ray-cast scans of known shapes: what polygons a wall, a box and a pillar give."""
import math
from dataclasses import replace

import numpy as np
import pytest
from perception_checks import PolygonSet
from perception_synthetic import rays_in_odom, synthetic_scan, wall

from nmpcb_common.geometry import Circle, ConvexPolygon
from nmpcb_common.vehicle import VehicleParams
from nmpcb_perception.params import PerceptionParams
from nmpcb_perception.pipeline import ScanToPolygons

PARAMS = replace(PerceptionParams(), fixed_sensor=True, max_polygons=1000)
W = PARAMS.range_noise
EPS = 1e-6


def perceive(obstacles, params=PARAMS, **scan_args):
    scan = synthetic_scan(obstacles, **scan_args)
    return scan, ScanToPolygons(params).process(scan)


def assert_hugs_the_returns(scan, result, band=W):
    """Every return within `band` of a polygon boundary, and no beam enters a polygon before its return."""
    assert result.rejected is None
    shapes = PolygonSet([o.vertices for o in result.obstacles])
    assert len(shapes.invalid()) == 0
    directions, ranges = rays_in_odom(scan, result.laser_pose)
    returns = result.laser_pose[:2] + ranges[:, None] * directions
    assert np.all(shapes.boundary_distance(returns, within=band + EPS) <= band + EPS)
    assert not shapes.crossed_by(result.laser_pose[:2], directions, ranges - 1e-3).any()


def width(vertices: np.ndarray) -> float:
    """Smallest distance between two parallel lines holding the polygon (its thickness).

    For a convex polygon, the least extent along one of its edge normals.
    """
    extent = ConvexPolygon(vertices).A @ vertices.T
    return float((extent.max(axis=1) - extent.min(axis=1)).min())


def assert_along_the_surface(shape, obstacle):
    """Assert that a piece hugs the shape's boundary.

    Never more than half the noise band outside it (where its ends reach past the last return,
    between beams), never deeper inside than the band plus the sag of a curved surface under its
    chord (each at most range_noise).
    """
    d = shape.signed_distance(obstacle.vertices)
    assert np.all(d <= W / 2 + 1e-3) and np.all(d >= -2 * W - 1e-3)


def test_a_wall_seen_obliquely_becomes_one_thin_polygon_behind_its_surface():
    # Surface y = 0.9 seen from the origin at up to 77 degrees of incidence; neither end face of
    # the wall is in view.
    scan, result = perceive([wall(-1.0, 1.0, 4.0, 1.0)])
    assert_hugs_the_returns(scan, result)
    assert len(result.obstacles) == 1
    v = result.obstacles[0].vertices
    assert abs(width(v) - W) < 1e-3, 'as thick as the sensor noise, no more'
    assert v[:, 1].min() >= 0.9 - 1e-3, 'never in front of the surface (free space)'
    assert v[:, 1].max() <= 0.9 + W + 1e-3
    assert v[:, 0].min() < -0.9 and v[:, 0].max() > 3.9, 'along the whole wall'


def test_a_wall_seen_edge_on_gives_thin_polygons_along_it_never_a_hull_into_free_space():
    # Incidence up to 88 degrees: the returns thin out along the wall and zig-zag with noise.
    rng = np.random.default_rng(3)
    scan, result = perceive([wall(-1.0, 1.0, 25.0, 1.0)], noise=0.4 * W, rng=rng)
    assert_hugs_the_returns(scan, result)
    noise = 0.4 * W
    # A short piece's fitted line leans with the noise, and its ends reach W/2 past its last
    # returns along that line (between beams, where no beam looked).
    reach = W / 2
    for obstacle in result.obstacles:
        v = obstacle.vertices
        assert width(v) <= W + 1e-3
        assert v[:, 1].min() >= 0.9 - noise - reach, 'never well in front of the returns'
        assert v[:, 1].max() <= 0.9 + noise + W + reach, 'as thick as the noise, behind the surface'


def test_a_noisy_wall_at_moderate_incidence_stays_one_polygon():
    rng = np.random.default_rng(5)
    scan, result = perceive([wall(-3.0, 2.0, 3.0, 2.0)], noise=0.4 * W, rng=rng)
    assert_hugs_the_returns(scan, result)
    assert len(result.obstacles) == 1


def test_a_box_seen_at_a_corner_becomes_one_convex_piece_per_visible_face():
    box = ConvexPolygon.rectangle(4.0, 0.0, 1.0, 1.0, yaw=math.radians(45))
    scan, result = perceive([box])
    assert_hugs_the_returns(scan, result)
    assert len(result.obstacles) == 2
    for obstacle in result.obstacles:
        assert_along_the_surface(box, obstacle)
        assert width(obstacle.vertices) <= W + 1e-3


def test_a_box_seen_face_on_becomes_one_piece():
    scan, result = perceive([ConvexPolygon.rectangle(4.0, 0.0, 1.0, 2.0)])
    assert_hugs_the_returns(scan, result)
    assert len(result.obstacles) == 1


def test_a_pillar_becomes_a_few_thin_pieces_on_its_near_side():
    pillar = Circle(np.array([3.0, 0.0]), 0.4)
    scan, result = perceive([pillar])
    assert_hugs_the_returns(scan, result)
    assert 2 <= len(result.obstacles) <= 12
    for obstacle in result.obstacles:
        assert_along_the_surface(pillar, obstacle)


def test_each_lone_return_gets_a_polygon_of_its_own():
    posts = [Circle(np.array([5.0, y]), 0.05) for y in (-2.0, 0.0, 2.0)]
    scan, result = perceive(posts)
    assert_hugs_the_returns(scan, result)
    assert len(result.obstacles) == 3


def test_a_static_scene_keeps_its_polygon_count_and_ids_from_scan_to_scan():
    """Stable: 30 scans with fresh noise from one pose keep the polygon counts and ids.

    Their polygon counts are within 2 of their median, within 1 for at least 90 % of the scans,
    and the walls keep their ids all along.
    """
    room = [wall(-6, -5, 6, -5), wall(6, -5, 6, 5), wall(6, 5, -6, 5), wall(-6, 5, -6, -5),
            ConvexPolygon.rectangle(2.0, 1.0, 1.0, 1.0, yaw=0.5), Circle(np.array([-2.0, -1.5]), 0.3)]
    core = ScanToPolygons(PARAMS)
    rng = np.random.default_rng(11)
    counts, wall_ids = [], []
    probes = np.array([[0.0, -4.9 - W / 2], [5.9 + W / 2, 0.0], [0.0, 4.9 + W / 2], [-5.9 - W / 2, 0.0]])
    for k in range(30):
        scan = synthetic_scan(room, stamp=0.1 * k, noise=0.4 * W, rng=rng)
        result = core.process(scan)
        assert_hugs_the_returns(scan, result)
        counts.append(result.pieces)
        ids = []
        for probe in probes:
            holding = [o.id for o in result.obstacles if o.polygon.signed_distance(probe)[0] <= 0]
            assert holding, 'each wall is covered in its middle'
            ids.append(holding[0])
        wall_ids.append(ids)
    off = np.abs(np.array(counts) - np.median(counts))
    assert off.max() <= 2 and np.mean(off <= 1) >= 0.9
    assert all(ids == wall_ids[0] for ids in wall_ids)


def test_over_max_polygons_the_ones_nearest_the_cars_footprint_are_kept_a_wall_ahead_before_pillars_beside_it():
    """A long car's base_link (its rear axle) is nearer to pillars beside it than to a wall ahead.

    The harsh graph's trap 5 collided so: the walls beside the car made more pieces than the cap,
    and the wall 1.5 m ahead of the bumper was left out. The cap keeps the nearest to the footprint.
    """
    vehicle = VehicleParams()                              # bumper 3.8 m ahead of base_link, 0.8 m wide each side
    pillars = [Circle([x, side * 2.9], 0.1) for x in np.arange(-1.0, 3.01, 0.5) for side in (-1, 1)]
    ahead = wall(5.5, -1.0, 5.5, 1.0)                    # 1.7 m ahead of the bumper; the pillars 2.0 m beside
    assert min(np.hypot(*p.center) for p in pillars) < 5.5 - 0.1
    _, result = perceive(pillars + [ahead], params=replace(PARAMS, max_polygons=4))
    assert result.total > 4 and len(result.obstacles) == 4
    assert vehicle.length - vehicle.rear_overhang < 5.0
    assert any(o.vertices[:, 0].min() > 5.0 for o in result.obstacles), 'the wall ahead was left out'


def test_the_noise_across_a_surface_is_measured_from_the_scans_whatever_its_size():
    """A wall 4 m ahead with 0.5 cm and 4 cm of noise (the kind sim's half, the harsh profile's).

    The core measures it (`range_noise_measured_m` on the node's diagnostics), on the first scan
    and one in noise_interval after it: what a user sets range_noise against. A band narrower
    than the noise breaks the wall into many pieces.
    """
    every = PARAMS.noise_interval
    for sigma in (0.005, 0.04):
        rng = np.random.default_rng(11)
        core = ScanToPolygons(PARAMS)
        noise = []
        for _ in range(5 * every):
            result = core.process(synthetic_scan([wall(-3.0, 4.0, 3.0, 4.0)], noise=sigma * math.sqrt(3.0), rng=rng))
            noise.append(result.noise)
        assert noise[0] > 0 and len(set(noise[:every])) == 1 and noise[every] != noise[0]
        assert result.noise == pytest.approx(sigma, rel=0.2)
    assert result.pieces > 10 and result.noise > PARAMS.range_noise / 2
