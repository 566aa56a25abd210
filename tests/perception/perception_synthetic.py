"""Synthetic laser scans: nmpcb_sim's LiDAR against known obstacles, with bounded noise."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from nmpcb_common.geometry import ConvexPolygon, Obstacle
from nmpcb_common.scan import LaserScanData
from nmpcb_sim.lidar import Lidar, LidarParams

BEAMS = 720
RANGE_MIN, RANGE_MAX = 0.05, 30.0


def synthetic_scan(obstacles: Sequence[Obstacle], laser_pose=(0.0, 0.0, 0.0), stamp: float = 0.0,
                   noise: float = 0.0, rng: np.random.Generator | None = None, beams: int = BEAMS,
                   fov: float = 2 * math.pi, frame_id: str = 'laser') -> LaserScanData:
    """Return a REP-117 scan from a laser at laser_pose (x, y, yaw in odom): +Inf where nothing is hit.

    noise: half-width of uniform range noise (m), so that it is bounded.
    """
    lidar = Lidar(LidarParams(beams=beams, fov=fov, range_min=RANGE_MIN, range_max=RANGE_MAX, noise_std=0.0))
    ranges = lidar.scan(np.asarray(laser_pose, dtype=float), obstacles).astype(float)
    if noise > 0:
        ranges = ranges + (rng or np.random.default_rng(0)).uniform(-noise, noise, beams)
    p = lidar.params
    return LaserScanData(stamp=stamp, frame_id=frame_id, angle_min=p.angle_min,
                         angle_increment=p.angle_increment, range_min=p.range_min, range_max=p.range_max,
                         ranges=ranges.astype(np.float32))


def wall(x0: float, y0: float, x1: float, y1: float, thickness: float = 0.2) -> ConvexPolygon:
    """Return a thin rectangle along the segment (x0, y0)-(x1, y1)."""
    d = np.array([x1 - x0, y1 - y0])
    n = np.array([-d[1], d[0]]) / np.hypot(*d) * thickness / 2
    a, b = np.array([x0, y0]), np.array([x1, y1])
    return ConvexPolygon(np.array([a - n, b - n, b + n, a + n]))


def returns_in_odom(scan: LaserScanData, laser_pose) -> np.ndarray:
    r = np.asarray(scan.ranges, dtype=float)
    ok = np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max)
    bearing = scan.bearings[ok] + laser_pose[2]
    return np.asarray(laser_pose[:2]) + r[ok, None] * np.column_stack([np.cos(bearing), np.sin(bearing)])


def rays_in_odom(scan: LaserScanData, laser_pose):
    """Return unit directions (odom) and ranges of the beams with a valid return."""
    r = np.asarray(scan.ranges, dtype=float)
    ok = np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max)
    bearing = scan.bearings[ok] + laser_pose[2]
    return np.column_stack([np.cos(bearing), np.sin(bearing)]), r[ok]
