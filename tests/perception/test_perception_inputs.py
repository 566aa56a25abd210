"""Bad scans and odometry: each is refused or cleaned per REP-117 and counted, never a crash.

Never a non-finite or non-convex polygon either.
"""
import math
from dataclasses import replace

import numpy as np
import pytest
from perception_checks import PolygonSet
from perception_synthetic import synthetic_scan, wall

from nmpcb_common.geometry import ConvexPolygon
from nmpcb_perception import odometry
from nmpcb_perception import scan as scan_module
from nmpcb_perception.params import PerceptionParams
from nmpcb_perception.pipeline import ScanToPolygons

ROOM = [wall(-5, -4, 5, -4), wall(5, -4, 5, 4), wall(5, 4, -5, 4), wall(-5, 4, -5, -4)]
FIXED = replace(PerceptionParams(), fixed_sensor=True)


def good_scan(**changes):
    scan = synthetic_scan(ROOM, stamp=1.0)
    return replace(scan, **changes)


def assert_sound(result):
    assert len(PolygonSet([o.vertices for o in result.obstacles]).invalid()) == 0
    for o in result.obstacles:
        ConvexPolygon(o.vertices)


def test_nan_inf_negative_zero_and_out_of_range_returns_are_dropped_and_counted():
    ranges = np.array(good_scan().ranges, dtype=np.float32)
    ranges[0:10] = np.nan
    ranges[10:20] = np.inf
    ranges[20:30] = -np.inf
    ranges[30:40] = -1.0
    ranges[40:50] = 0.0
    ranges[50:60] = 1e6
    result = ScanToPolygons(FIXED).process(good_scan(ranges=ranges))
    assert result.rejected is None
    assert result.dropped == {'nan': 10, 'no_return': 10, 'too_close': 10, 'below_range_min': 20,
                              'above_range_max': 10}
    assert result.points_kept == len(ranges) - 60
    assert_sound(result)


def test_a_scan_of_nothing_but_nan_gives_no_polygon_and_no_crash():
    ranges = np.full(720, np.nan, dtype=np.float32)
    result = ScanToPolygons(FIXED).process(good_scan(ranges=ranges))
    assert result.rejected is None
    assert result.obstacles == [] and result.dropped['nan'] == 720


def test_a_scan_of_nothing_but_no_returns_clears_what_was_remembered():
    core = ScanToPolygons(FIXED)
    assert core.process(good_scan()).obstacles
    # REP-117 +Inf: the beams saw nothing within range_max, so the walls are gone.
    empty = core.process(good_scan(stamp=1.1, ranges=np.full(720, np.inf, dtype=np.float32)))
    assert empty.obstacles == []


@pytest.mark.parametrize('changes, reason', [
    ({'ranges': np.zeros(0, dtype=np.float32)}, scan_module.EMPTY),
    ({'intensities_length': 7}, scan_module.INTENSITIES_MISMATCH),
    ({'angle_increment': 0.0}, scan_module.BAD_INCREMENT),
    ({'angle_increment': -0.01}, scan_module.BAD_INCREMENT),
    ({'angle_increment': math.nan}, scan_module.BAD_GEOMETRY),
    ({'angle_min': math.inf}, scan_module.BAD_GEOMETRY),
    ({'range_min': 5.0, 'range_max': 1.0}, scan_module.BAD_LIMITS),
    ({'range_max': math.nan}, scan_module.BAD_LIMITS),
    ({'frame_id': 'base_link'}, scan_module.WRONG_FRAME),
])
def test_a_malformed_scan_is_rejected_with_its_reason(changes, reason):
    core = ScanToPolygons(FIXED)
    result = core.process(good_scan(**changes))
    assert result.rejected == reason
    assert result.obstacles == []


def test_intensities_may_be_absent_or_match_the_ranges():
    core = ScanToPolygons(FIXED)
    assert core.process(good_scan(intensities_length=0)).rejected is None
    assert core.process(good_scan(stamp=1.1, intensities_length=720)).rejected is None


def test_a_leading_slash_in_the_frame_id_is_the_same_frame():
    assert ScanToPolygons(FIXED).process(good_scan(frame_id='/laser')).rejected is None


def test_without_odometry_a_moving_sensor_scan_is_rejected_and_a_fixed_one_is_not():
    assert ScanToPolygons(PerceptionParams()).process(good_scan()).rejected == odometry.NO_ODOMETRY
    assert ScanToPolygons(FIXED).process(good_scan()).rejected is None


def test_a_scan_older_or_much_newer_than_the_odometry_is_rejected():
    core = ScanToPolygons(PerceptionParams())
    for t in np.arange(10.0, 11.01, 0.02):
        core.add_odometry(t, 0.0, 0.0, 0.0)
    assert core.process(good_scan(stamp=9.5)).rejected == odometry.OLDER_THAN_ODOMETRY
    assert core.process(good_scan(stamp=12.0)).rejected == odometry.NEWER_THAN_ODOMETRY
    assert core.process(good_scan(stamp=10.5)).rejected is None


def test_the_pose_at_a_scan_is_interpolated_between_odometry_samples():
    buffer = odometry.PoseBuffer(duration=2.0, max_extrapolation=0.05)
    buffer.add(1.0, 0.0, 0.0, math.pi - 0.1)
    buffer.add(2.0, 2.0, 4.0, -math.pi + 0.1)  # heading crosses the +-pi seam
    pose, problem = buffer.pose_at(1.5)
    assert problem is None
    np.testing.assert_allclose(pose[:2], [1.0, 2.0])
    assert abs(abs(pose[2]) - math.pi) < 1e-9
    pose, problem = buffer.pose_at(2.04)  # a little past the newest: its motion continued
    np.testing.assert_allclose(pose[:2], [2.08, 4.16])


def test_odometry_is_refused_when_non_finite_or_out_of_order_and_restarts_after_a_jump_back():
    buffer = odometry.PoseBuffer(duration=2.0, max_extrapolation=0.0)
    assert buffer.add(5.0, 0.0, 0.0, 0.0) is None
    assert buffer.add(6.0, math.nan, 0.0, 0.0) == odometry.ODOM_NON_FINITE
    assert buffer.add(4.5, 0.0, 0.0, 0.0) == odometry.ODOM_OUT_OF_ORDER
    assert buffer.add(1.0, 0.0, 0.0, 0.0) == odometry.ODOM_TIME_JUMPED_BACK
    assert len(buffer) == 1 and buffer.pose_at(1.0)[1] is None


def test_odometry_older_than_the_buffer_is_forgotten():
    buffer = odometry.PoseBuffer(duration=1.0, max_extrapolation=0.0)
    for t in np.arange(0.0, 3.01, 0.1):
        buffer.add(t, t, 0.0, 0.0)
    assert buffer.pose_at(1.5)[1] == odometry.OLDER_THAN_ODOMETRY
    assert buffer.pose_at(2.5)[1] is None


def test_the_laser_mounting_pose_places_the_polygons_in_odom():
    # The robot at (10, 5) facing +y, the laser 1.5 m ahead of base_link and turned by -pi/2, so
    # the laser faces +x; a wall 3 m ahead of the laser in odom is then at x = 13.
    params = replace(PerceptionParams(), mount_x=1.5, mount_yaw=-math.pi / 2)
    core = ScanToPolygons(params)
    core.add_odometry(1.0, 10.0, 5.0, math.pi / 2)
    laser_pose = (10.0, 6.5, 0.0)
    target = wall(13.1, 0.0, 13.1, 13.0)
    result = core.process(synthetic_scan([target], laser_pose=laser_pose, stamp=1.0))
    assert result.rejected is None
    np.testing.assert_allclose(result.laser_pose, laser_pose, atol=1e-12)
    assert result.obstacles
    half = params.range_noise / 2
    for o in result.obstacles:
        assert np.all(np.abs(o.vertices[:, 0] - (13.0 + half)) <= half + 0.03)


def test_bad_parameters_are_refused_with_their_name():
    with pytest.raises(ValueError, match='range_noise'):
        PerceptionParams(range_noise=0.0)
    with pytest.raises(ValueError, match='breakpoint_min_incidence'):
        PerceptionParams(breakpoint_min_incidence=2.0)
    with pytest.raises(ValueError, match='max_polygons'):
        PerceptionParams(max_polygons=-1)
