"""scan_to_polygons: LaserScan + Odometry in, convex obstacle polygons in odom out.

Subscribes `scan` (SensorData) and `odom` (reliable, taken at each scan); publishes `obstacles` (MarkerArray: a
DELETEALL, then one closed LINE_STRIP per polygon, stamped with the scan), right after it
`obstacles/tracks` (PointCloud2: the velocity of each tracked obstacle id, the same stamp;
not with `tracking.enabled` false), `obstacles/polygons` (one PolygonInstanceStamped per
polygon) and `diagnostics`. All the work is in
nmpcb_perception.pipeline; this node converts messages, declares parameters and schedules.
"""
from __future__ import annotations

import time
from typing import Optional

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PolygonInstanceStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import LaserScan, PointCloud2
from visualization_msgs.msg import MarkerArray

from nmpcb_common.cdr import decode_odometry, encode_polygon_instance
from nmpcb_common.marker_cdr import encode_obstacles
from nmpcb_common.msgconv import scan_from_msg
from nmpcb_common.node import (
    LATEST_QOS,
    RELIABLE_QOS,
    SENSOR_QOS,
    Diagnostics,
    Intake,
    declare_parameters,
    spin_node,
)
from nmpcb_common.tracks_cdr import encode_tracks
from nmpcb_common.vehicle import VehicleParams
from nmpcb_perception.odometry import NEWER_THAN_ODOMETRY
from nmpcb_perception.params import PerceptionParams
from nmpcb_perception.pipeline import ScanResult, ScanToPolygons
from nmpcb_perception.scan import normalise_frame

PARAMETERS = (('', PerceptionParams), ('vehicle.', VehicleParams))


class PerceptionNode(Node):
    def __init__(self, **node_options):
        super().__init__('scan_to_polygons', **node_options)
        self.params, vehicle = declare_parameters(self, PARAMETERS)
        self.core = ScanToPolygons(self.params, vehicle)
        self.diagnostics = Diagnostics(self)
        self._markers = self.create_publisher(MarkerArray, 'obstacles', LATEST_QOS)
        self._tracks = self.create_publisher(PointCloud2, 'obstacles/tracks', LATEST_QOS) \
            if self.params.tracking.enabled else None
        # SensorData QoS, with a history deep enough that one scan's burst of polygons fits.
        burst = QoSProfile(depth=max(self.params.max_polygons, SENSOR_QOS.depth),
                           reliability=SENSOR_QOS.reliability, durability=SENSOR_QOS.durability)
        self._polygons = self.create_publisher(PolygonInstanceStamped, 'obstacles/polygons', burst)
        self.create_subscription(LaserScan, 'scan', self._on_scan, SENSOR_QOS)
        # The odometry (50 Hz) is taken at each scan, as bytes: no wake-up per message, and cdr
        # reads them several times faster than rclpy builds them.
        self._intake = self._odom = None
        if not self.params.fixed_sensor:
            self._intake = Intake(self)
            self._odom = self._intake.subscribe(Odometry, 'odom', QoSProfile(
                depth=self.params.odom_queue_depth, reliability=RELIABLE_QOS.reliability))
        # A scan stamped after the newest odometry waits for the odometry that covers it.
        self._waiting: Optional[LaserScan] = None
        self._wait_timer = self.create_timer(self.params.odom_wait_period, self._retry_waiting)
        self._wait_timer.cancel()

    def destroy_node(self) -> None:
        if self._intake is not None:
            self._intake.destroy()
        super().destroy_node()

    def _take_odometry(self) -> None:
        if self._odom is not None:
            for data, _ in Intake.take(self._odom):
                self._on_odom(data)

    def _on_odom(self, data: bytes) -> None:
        self.diagnostics.count('odom_received')
        odom = self.diagnostics.decoded(decode_odometry, data, 'odom_rejected_malformed', 'odom')
        if odom is None:
            return
        if normalise_frame(odom.frame_id) != normalise_frame(self.params.odom_frame):
            self.diagnostics.count('odom_rejected_wrong_frame')
            return
        problem = self.core.add_odometry(odom.stamp, odom.x, odom.y, odom.yaw)
        if problem is not None:
            self.diagnostics.count(f'odom_rejected_{problem}')

    def _on_scan(self, msg: LaserScan) -> None:
        self.diagnostics.count('scans_received')
        if self._waiting is not None:
            self.diagnostics.count('scans_superseded_waiting_for_odom')
            self.diagnostics.status(DiagnosticStatus.WARN, 'scans are newer than the odometry')
            self._waiting = None
            self._wait_timer.cancel()
        self._take_odometry()
        self._process(msg)

    def _retry_waiting(self) -> None:
        self._take_odometry()
        waiting, self._waiting = self._waiting, None
        self._wait_timer.cancel()
        if waiting is not None:
            self._process(waiting)

    def _process(self, msg: LaserScan) -> None:
        start = time.perf_counter()
        result = self.core.process(scan_from_msg(msg))
        elapsed_ms = (time.perf_counter() - start) * 1e3
        if result.rejected == NEWER_THAN_ODOMETRY:
            self._waiting = msg
            self._wait_timer.reset()
            return
        if result.rejected is not None:
            self.diagnostics.count(f'rejected_{result.rejected}')
            self.diagnostics.status(DiagnosticStatus.WARN, f'last scan rejected: {result.rejected}')
            return
        self._publish(msg, result)
        self._report(result, elapsed_ms)

    def _publish(self, msg: LaserScan, result: ScanResult) -> None:
        frame = self.params.odom_frame
        stamp = msg.header.stamp
        # The tracks go first: the controller steps as the obstacles arrive, and pairs them by stamp.
        if self._tracks is not None:
            self._tracks.publish(encode_tracks(result.tracks, stamp.sec, stamp.nanosec, frame))
        self._markers.publish(encode_obstacles([(o.id, o) for o in result.obstacles], stamp.sec, stamp.nanosec,
                                               frame, self.params.marker_line_width))
        for obstacle in result.obstacles:
            self._polygons.publish(encode_polygon_instance(obstacle.id, obstacle.vertices, stamp.sec, stamp.nanosec,
                                                           frame))

    def _report(self, result: ScanResult, elapsed_ms: float) -> None:
        d = self.diagnostics
        d.count('scans_processed')
        d.count('points_kept', result.points_kept)
        for reason, n in result.dropped.items():
            d.count(f'points_dropped_{reason}', n)
        stats = self.core.memory.stats
        d.set('polygons', len(result.obstacles))
        d.set('polygons_before_cap', result.total)
        d.set('polygons_from_this_scan', result.pieces)
        d.set('range_noise_measured_m', result.noise)
        d.set('remembered_polygons', stats.remembered_polygons)
        d.set('remembered_points', stats.remembered_points)
        d.set('remembered_dropped_crossing_free_space', stats.dropped_crossing_free_space)
        d.set('tracked', len(result.tracks.ids))
        d.set('moving', int(result.tracks.moving.sum()))
        d.set('processing_ms', elapsed_ms)
        d.set('processing_ms_max', max(elapsed_ms, d.values.get('processing_ms_max', 0.0)))
        d.status(DiagnosticStatus.OK, 'ok')


def main(args=None) -> None:
    spin_node(PerceptionNode, args)


if __name__ == '__main__':
    main()
