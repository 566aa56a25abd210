"""The scan_to_polygons node as a real process.

Real SICK scans and odometry in, the obstacle contract out (DELETEALL, then closed LINE_STRIPs,
stamped with the scan); bad scans are counted on diagnostics, never a crash.
"""
import array
import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonInstanceStamped
from nav_msgs.msg import Odometry
from perception_synthetic import synthetic_scan, wall
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from sensor_msgs.msg import LaserScan, PointCloud2, PointField
from visualization_msgs.msg import Marker, MarkerArray

from nmpcb_common.geometry import Circle
from nmpcb_common.marker_cdr import decode_obstacles
from nmpcb_common.msgconv import seconds_to_stamp, stamp_to_seconds, yaw_to_quaternion
from nmpcb_common.node import LATEST_QOS, SENSOR_QOS
from nmpcb_common.tracks_cdr import decode_tracks
from nmpcb_evaluation.testing import Graph

NODE = 'scan_to_polygons'
SCANS = 50
MAX_POLYGONS = 40


def scan_msg(scan, stamp=None, ranges=None, frame_id=None) -> LaserScan:
    msg = LaserScan()
    msg.header.stamp = seconds_to_stamp(scan.stamp if stamp is None else stamp)
    msg.header.frame_id = frame_id or scan.frame_id
    msg.angle_min = scan.angle_min
    msg.angle_increment = scan.angle_increment
    msg.angle_max = scan.angle_min + scan.angle_increment * (len(scan.ranges) - 1)
    msg.range_min, msg.range_max = scan.range_min, scan.range_max
    msg.ranges = array.array('f', np.asarray(scan.ranges if ranges is None else ranges, dtype=np.float32))
    return msg


def odom_msg(stamp, x, y, yaw) -> Odometry:
    msg = Odometry()
    msg.header.stamp = seconds_to_stamp(stamp)
    msg.header.frame_id, msg.child_frame_id = 'odom', 'base_link'
    msg.pose.pose.position.x, msg.pose.pose.position.y = float(x), float(y)
    msg.pose.pose.orientation = yaw_to_quaternion(float(yaw))
    return msg


def diagnostic_values(msg: DiagnosticArray) -> dict:
    for status in msg.status:
        if NODE in status.name:
            return {kv.key: kv.value for kv in status.values}
    return {}


def wait_until(done, timeout, what):
    deadline = time.monotonic() + timeout
    while not done():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.05)


@pytest.fixture
def graph():
    with Graph(config=None) as g:
        g.start(NODE, 'nmpcb_perception.perception_node', params={'max_polygons': MAX_POLYGONS})
        yield g


def connect(graph):
    scan_pub = graph.publisher('scan', LaserScan)
    odom_pub = graph.publisher('odom', Odometry)
    markers = graph.subscribe('obstacles', MarkerArray)
    polygons = graph.subscribe('obstacles/polygons', PolygonInstanceStamped,
                               QoSProfile(depth=MAX_POLYGONS, reliability=SENSOR_QOS.reliability))
    wait_until(lambda: scan_pub.get_subscription_count() > 0 and odom_pub.get_subscription_count() > 0
               and graph.node.count_publishers('obstacles') > 0, 20.0, 'the node to come up')
    return scan_pub, odom_pub, markers, polygons


def first_set(scan_pub, odom_pub, markers, scan, odom) -> None:
    """Repeat the first scan, with its odometry (stamp, x, y, yaw), until its set arrives.

    The first messages may beat discovery.
    """
    deadline = time.monotonic() + 15.0
    while not markers:
        assert time.monotonic() < deadline, 'no obstacle set for the first scan'
        odom_pub.publish(odom_msg(*odom))
        time.sleep(0.05)
        scan_pub.publish(scan_msg(scan))
        time.sleep(0.2)


def test_real_scans_give_atomic_sets_of_closed_line_strips(graph, sick):
    scan_pub, odom_pub, markers, polygons = connect(graph)
    sent = set()
    for scan, odom in zip(sick.scans[:SCANS], sick.odom[:SCANS]):
        assert odom[0] == scan.stamp
        odom_pub.publish(odom_msg(*odom))
        time.sleep(0.01)
        scan_pub.publish(scan_msg(scan))
        sent.add(round(scan.stamp, 6))
        time.sleep(0.04)
    wait_until(lambda: len(markers) >= SCANS * 0.8, 15.0, 'obstacle sets')

    for _, msg in list(markers):
        first, strips = msg.markers[0], msg.markers[1:]
        assert first.action == Marker.DELETEALL
        assert first.header.frame_id == 'odom'
        assert 0 < len(strips) <= MAX_POLYGONS
        stamp = round(stamp_to_seconds(first.header.stamp), 6)
        assert stamp in sent
        assert len({m.id for m in strips}) == len(strips), 'ids are unique within a set'
        for m in strips:
            assert m.type == Marker.LINE_STRIP and m.action == Marker.ADD and m.ns == 'obstacles'
            assert m.header.frame_id == 'odom' and round(stamp_to_seconds(m.header.stamp), 6) == stamp
            assert len(m.points) >= 4
            assert (m.points[0].x, m.points[0].y) == (m.points[-1].x, m.points[-1].y), 'closed'
        parsed, rejected, _ = decode_obstacles(serialize_message(msg))
        assert rejected == 0 and len(parsed) == len(strips)

    # The same polygons, one message each, on obstacles/polygons.
    last = markers[-1][1]
    last_ids = {m.id for m in last.markers[1:]}
    wait_until(lambda: last_ids <= {p.polygon.id for _, p in polygons}, 5.0, 'polygon instances')
    instance = next(p for _, p in reversed(polygons) if p.polygon.id in last_ids)
    assert instance.header.frame_id == 'odom' and len(instance.polygon.polygon.points) >= 3
    # Ids carry over from scan to scan: most of one set's ids are in the next.
    sets = [{m.id for m in msg.markers[1:]} for _, msg in markers]
    carried = [len(a & b) / len(b) for a, b in zip(sets[:-1], sets[1:])]
    assert np.median(carried) >= 0.6


def test_a_nan_scan_and_a_foreign_frame_are_counted_not_fatal(graph, sick):
    scan_pub, odom_pub, markers, _ = connect(graph)
    scan, odom = sick.scans[0], sick.odom[0]
    first_set(scan_pub, odom_pub, markers, scan, odom)
    before = diagnostic_values(graph.wait_for('diagnostics', DiagnosticArray,
                                              lambda m: 'scans_processed' in diagnostic_values(m)))

    stamp = scan.stamp + 0.1
    odom_pub.publish(odom_msg(stamp, *odom[1:]))
    time.sleep(0.05)
    nan = np.full(len(scan.ranges), np.nan, dtype=np.float32)
    scan_pub.publish(scan_msg(scan, stamp=stamp, ranges=nan))
    scan_pub.publish(scan_msg(scan, stamp=stamp, frame_id='base_link'))

    after = diagnostic_values(graph.wait_for(
        'diagnostics', DiagnosticArray,
        lambda m: int(diagnostic_values(m).get('points_dropped_nan', 0)) >= len(nan)
        and int(diagnostic_values(m).get('rejected_wrong_frame', 0)) >= 1, timeout=10.0))
    assert int(after['scans_processed']) == int(before['scans_processed']) + 1
    assert int(after['points_kept']) == int(before['points_kept'])
    # The NaN scan still gives its atomic set: what the memory holds, stamped with that scan.
    wait_until(lambda: any(math.isclose(stamp_to_seconds(m.markers[0].header.stamp), stamp, abs_tol=1e-6)
                           for _, m in markers), 5.0, 'the set of the NaN scan')
    assert not graph.group.dead()


TRACK_FIELDS = [('id', PointField.UINT32), ('x', PointField.FLOAT32), ('y', PointField.FLOAT32),
                ('vx', PointField.FLOAT32), ('vy', PointField.FLOAT32), ('var_vx', PointField.FLOAT32),
                ('cov_vxvy', PointField.FLOAT32), ('var_vy', PointField.FLOAT32), ('moving', PointField.UINT8)]


def test_a_walker_has_its_velocity_on_obstacles_tracks_stamped_like_its_obstacles(graph):
    """The walker crosses 4 m ahead at 1.2 m/s, 10 scans a second; the car stands."""
    scan_pub, odom_pub, markers, _ = connect(graph)
    tracks = graph.subscribe('obstacles/tracks', PointCloud2, LATEST_QOS)
    velocity = np.array([0.0, 1.2])
    back = wall(9.0, -6.0, 9.0, 6.0)
    t0 = 100.0
    stamps = []
    for k in range(40):
        t = t0 + 0.1 * k
        walker = np.array([4.0, -2.4]) + velocity * 0.1 * k
        scan = synthetic_scan([Circle(walker, 0.25), back], stamp=t, noise=0.02, rng=np.random.default_rng(k))
        odom_pub.publish(odom_msg(t, 0.0, 0.0, 0.0))
        time.sleep(0.01)
        scan_pub.publish(scan_msg(scan))
        stamps.append(round(t, 6))
        time.sleep(0.05)
    wait_until(lambda: len(tracks) >= 30 and len(markers) >= 30, 15.0, 'tracks')

    by_stamp = {round(stamp_to_seconds(m.markers[0].header.stamp), 6): m for _, m in markers}
    walker_rows = 0
    for _, cloud in tracks:
        stamp = round(stamp_to_seconds(cloud.header.stamp), 6)
        assert stamp in stamps and stamp in by_stamp, 'each tracks message pairs with the obstacles of its scan'
        assert cloud.header.frame_id == 'odom'
        assert (cloud.height, cloud.is_dense, cloud.is_bigendian) == (1, True, False)
        assert [(f.name, f.datatype) for f in cloud.fields] == TRACK_FIELDS
        decoded = decode_tracks(serialize_message(cloud))
        assert len(decoded.ids) == cloud.width
        published = {m.id for m in by_stamp[stamp].markers[1:]}
        assert set(decoded.ids.tolist()) <= published, 'rows are of obstacle ids published in that scan'
        assert np.all(np.linalg.eigvalsh(decoded.covariances) >= 0)
        k = stamps.index(stamp)
        if k < 15:
            continue
        walker = np.array([4.0, -2.4]) + velocity * 0.1 * k
        mine = np.hypot(*(decoded.positions - walker).T) < 0.5
        assert mine.any(), f'scan {k}: the walker has no row'
        assert np.all(decoded.moving[mine])
        assert np.all(np.hypot(*(decoded.velocities[mine] - velocity).T) <= 0.2)
        assert not decoded.moving[~mine].any(), 'the wall stands still'
        walker_rows += 1
    assert walker_rows >= 15


def test_a_scan_newer_than_the_odometry_waits_for_the_odometry_that_covers_it(graph):
    scan_pub, odom_pub, markers, _ = connect(graph)
    t0 = 50.0
    scan = synthetic_scan([wall(4.0, -3.0, 4.0, 3.0)], stamp=t0)
    first_set(scan_pub, odom_pub, markers, scan, (t0, 0.0, 0.0, 0.0))

    # Far beyond max_pose_extrapolation (0.05 s) of the newest odometry: no pose yet.
    stamp = t0 + 1.0
    odom_pub.publish(odom_msg(t0 + 0.5, 0.0, 0.0, 0.0))
    time.sleep(0.05)
    scan_pub.publish(scan_msg(scan, stamp=stamp))

    def answered():
        return any(math.isclose(stamp_to_seconds(m.markers[0].header.stamp), stamp, abs_tol=1e-6) for _, m in markers)
    time.sleep(0.3)
    assert not answered(), 'the scan had no pose, yet it was answered'
    odom_pub.publish(odom_msg(stamp + 0.02, 0.0, 0.0, 0.0))
    wait_until(answered, 2.0, 'the set of the scan, once its odometry came')
    values = diagnostic_values(graph.wait_for('diagnostics', DiagnosticArray,
                                              lambda m: 'scans_processed' in diagnostic_values(m)))
    assert values.get('scans_superseded_waiting_for_odom', '0') == '0'
