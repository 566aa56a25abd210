"""LaserScan + odometry -> convex obstacle polygons in odom: the whole perception core.

Usage:

    core = ScanToPolygons(PerceptionParams())
    core.add_odometry(stamp, x, y, yaw)
    result = core.process(LaserScanData(...))
    for obstacle in result.obstacles:       # nearest first, at most max_polygons
        obstacle.id, obstacle.vertices, obstacle.polygon.A, obstacle.polygon.b
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional

import numpy as np

from nmpcb_common.scan import LaserScanData
from nmpcb_perception.memory import ObstacleMemory, TrackedPolygon
from nmpcb_perception.odometry import PoseBuffer, compose
from nmpcb_perception.params import PerceptionParams
from nmpcb_perception.polygons import Ragged
from nmpcb_perception.scan import classify_beams, scan_problem
from nmpcb_perception.segmentation import cluster_starts, expand_ranges, split_and_merge
from nmpcb_perception.view import ScanView


@dataclass
class ScanResult:
    stamp: float
    obstacles: List[TrackedPolygon] = field(default_factory=list)
    rejected: Optional[str] = None         # why the scan was not used (then nothing else is set)
    points_kept: int = 0
    dropped: Dict[str, int] = field(default_factory=dict)   # beams dropped, by REP-117 reason
    pieces: int = 0                        # polygons from this scan's own returns
    total: int = 0                         # polygons before the max_polygons cap
    laser_pose: Optional[np.ndarray] = None


class ScanToPolygons:
    def __init__(self, params: PerceptionParams = PerceptionParams()):
        self.params = params
        self.poses = PoseBuffer(params.odom_buffer_duration, params.max_pose_extrapolation)
        self.memory = ObstacleMemory(params.persistence_time, params.persistence_radius,
                                     params.reobserve_distance, params.min_remembered_returns,
                                     band=params.range_noise,
                                     thickness=params.range_noise)
        self._last_stamp = -math.inf

    def add_odometry(self, stamp: float, x: float, y: float, yaw: float) -> Optional[str]:
        """Buffer a base_link pose in odom; returns why it was refused, or None."""
        return self.poses.add(stamp, x, y, yaw)

    def robot_pose(self, stamp: float):
        """(base_link pose in odom at stamp, None) or (None, reason)."""
        if self.params.fixed_sensor:
            return np.zeros(3), None
        return self.poses.pose_at(stamp)

    def process(self, scan: LaserScanData) -> ScanResult:
        """Return the obstacle polygons after this scan, or the reason the scan was refused.

        The polygons are the scan's own, and those remembered.
        """
        p = self.params
        problem = scan_problem(scan, p.laser_frame)
        if problem is not None:
            return ScanResult(scan.stamp, rejected=problem)
        robot, problem = self.robot_pose(scan.stamp)
        if problem is not None:
            return ScanResult(scan.stamp, rejected=problem)
        if scan.stamp < self._last_stamp:
            # Time went backwards (a bag restarted, a sim reset): what was remembered is stale.
            self.memory.clear()
        self._last_stamp = scan.stamp
        laser = compose(robot, (p.mount_x, p.mount_y, p.mount_yaw))

        beams = classify_beams(scan)
        ranges = np.asarray(scan.ranges, dtype=float)
        bearings = scan.bearings
        valid = np.flatnonzero(beams.valid)
        r, phi = ranges[valid], bearings[valid]
        points = r[:, None] * np.column_stack([np.cos(phi), np.sin(phi)])
        no_return_before = np.cumsum(beams.no_return)
        apart = (no_return_before[valid[1:]] - no_return_before[valid[:-1]] > 0) | \
            (np.diff(valid) > p.breakpoint_max_skipped_beams + 1)
        starts = cluster_starts(points, r, phi, apart, p.breakpoint_distance, p.breakpoint_min_incidence)
        first, last = split_and_merge(points, starts, p.range_noise)
        idx, owner = expand_ranges(first, last)

        view = self._view(scan, beams, ranges, bearings, valid, points, starts, first, last)
        every = self.memory.update(points[idx], owner, len(first), view, laser, robot[:2], scan.stamp)
        chosen = nearest(every.vertices, robot[:2], p.max_polygons)
        return ScanResult(scan.stamp, obstacles=[every.polygon(k) for k in chosen], points_kept=len(valid),
                          dropped=beams.dropped, pieces=len(first), total=len(every.ids), laser_pose=laser)

    def _view(self, scan, beams, ranges, bearings, valid, points, starts, first, last) -> ScanView:
        b = len(ranges)
        beam_range = np.where(beams.valid, ranges, np.nan)
        beam_point = np.full((b, 2), np.nan)
        beam_point[valid] = points
        cluster = np.full(b, -1)
        begins = np.zeros(len(valid), dtype=int)
        begins[starts] = 1
        cluster[valid] = np.cumsum(begins) - 1
        piece = np.full(b, -1)
        # A return shared by two pieces (a corner) is looked up as the later piece's.
        for_piece = np.zeros(len(valid), dtype=int)
        np.maximum.at(for_piece, first, np.arange(len(first)))
        piece[valid] = np.maximum.accumulate(for_piece) if len(valid) else for_piece
        return ScanView(angle_min=scan.angle_min, angle_increment=scan.angle_increment,
                        full_circle=scan.full_circle, range_min=scan.range_min,
                        range_max=scan.range_max, beam_range=beam_range,
                        beam_free=np.where(beams.no_return, scan.range_max, beam_range),
                        beam_bearing=bearings, beam_point=beam_point, beam_cluster=cluster,
                        beam_piece=piece, floor=self.params.breakpoint_distance,
                        min_incidence=self.params.breakpoint_min_incidence)


def distances_to(vertices: Ragged, point: np.ndarray) -> np.ndarray:
    """Euclidean distance from a point to each convex polygon (counter-clockwise; 0 inside)."""
    if not len(vertices):
        return np.zeros(0)
    flat, sizes = vertices.flat, vertices.size
    starts = vertices.start
    nxt = np.arange(1, len(flat) + 1)
    nxt[starts + sizes - 1] = starts
    ab = flat[nxt] - flat
    ap = point - flat
    t = np.clip((ap * ab).sum(axis=1) / np.maximum((ab * ab).sum(axis=1), 1e-18), 0.0, 1.0)
    edge = np.hypot(*(ap - t[:, None] * ab).T)
    inside = np.minimum.reduceat(ab[:, 0] * ap[:, 1] - ab[:, 1] * ap[:, 0], starts) >= 0
    return np.where(inside, 0.0, np.minimum.reduceat(edge, starts))


def nearest(vertices: Ragged, point: np.ndarray, limit: int) -> List[int]:
    """Return the indices of the `limit` polygons nearest to a point, nearest first."""
    return np.argsort(distances_to(vertices, point), kind='stable')[:limit].tolist()
