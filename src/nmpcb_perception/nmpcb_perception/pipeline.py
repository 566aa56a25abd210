"""LaserScan + odometry -> convex obstacle polygons in odom: the whole perception core.

Usage:

    core = ScanToPolygons(PerceptionParams(), VehicleParams())
    core.add_odometry(stamp, x, y, yaw)
    result = core.process(LaserScanData(...))
    for obstacle in result.obstacles:       # nearest the car's footprint first, at most max_polygons
        obstacle.id, obstacle.vertices, obstacle.polygon.A, obstacle.polygon.b
    result.tracks                           # velocities of the published ids it tracks

Each object of the scan (a cluster of its segmentation) is tracked (nmpcb_perception.tracking);
the returns of those judged moving are forgotten by the memory one scan after they were seen,
and where they lay in the scans before, so that no ghost stays behind them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional

import numpy as np

from nmpcb_common.obstacles import box_distance
from nmpcb_common.scan import LaserScanData
from nmpcb_common.tracks_cdr import ObstacleTracks
from nmpcb_common.vehicle import VehicleParams
from nmpcb_perception.memory import ObstacleMemory, TrackedPolygon
from nmpcb_perception.odometry import PoseBuffer, compose
from nmpcb_perception.params import PerceptionParams
from nmpcb_perception.polygons import Ragged
from nmpcb_perception.scan import classify_beams, scan_problem
from nmpcb_perception.segmentation import cluster_starts, expand_ranges, split_and_merge
from nmpcb_perception.tracking import Clusters, Tracker, TrackUpdate
from nmpcb_perception.view import ScanView

# Fewer neighbouring triples than this in a scan tell nothing of its noise.
MIN_NOISE_SAMPLES = 30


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
    tracks: ObstacleTracks = field(default_factory=ObstacleTracks.empty)   # of the published obstacles
    noise: float = 0.0                     # m, the noise across surfaces measured so far (standard deviation)


class ScanToPolygons:
    def __init__(self, params: PerceptionParams = PerceptionParams(), vehicle: VehicleParams = VehicleParams()):
        self.params = params
        self.vehicle = vehicle
        self.poses = PoseBuffer(params.odom_buffer_duration, params.max_pose_extrapolation)
        self.memory = ObstacleMemory(params.persistence_time, params.persistence_radius,
                                     params.reobserve_distance, params.min_remembered_returns,
                                     band=params.range_noise,
                                     thickness=params.range_noise)
        self.tracker = Tracker(params.tracking) if params.tracking.enabled else None
        self._last_stamp = -math.inf
        self._directions_key = None
        self._directions = None
        self.noise = 0.0                    # m, the measured noise across surfaces (0 before it is measured)
        self._scans_to_noise = 0            # scans until the next measurement of it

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
            if self.tracker is not None:
                self.tracker.reset()
        self._last_stamp = scan.stamp
        laser = compose(robot, (p.mount_x, p.mount_y, p.mount_yaw))

        beams = classify_beams(scan)
        ranges = beams.ranges
        bearings, directions = self._beam_directions(scan)
        valid = beams.valid.nonzero()[0]
        r, phi = ranges[valid], bearings[valid]
        points = r[:, None] * directions[valid]
        no_return_before = beams.no_return.cumsum()[valid]
        apart = (no_return_before[1:] - no_return_before[:-1] > 0) | \
            (valid[1:] - valid[:-1] > p.breakpoint_max_skipped_beams + 1)
        starts = cluster_starts(points, r, phi, apart, p.breakpoint_distance, p.breakpoint_min_incidence)
        self._measure_noise(points, valid, starts)
        first, last = split_and_merge(points, starts, p.range_noise)
        idx, owner = expand_ranges(first, last)

        view = self._view(scan, beams, directions, valid, points, starts, first)
        update = None
        if self.tracker is not None:
            ends = np.empty_like(starts)
            ends[:-1] = starts[1:]
            ends[-1:] = len(valid)
            clusters = clusters_in_odom(points, starts, ends, laser, p.range_noise, scan.angle_increment,
                                        seen_whole(view, valid, starts, ends))
            update = self.tracker.update(clusters, scan.stamp)
        every = self.memory.update(points[idx], owner, len(first), view, laser, robot[:2], scan.stamp,
                                   forget=None if update is None else update.zones)
        chosen = nearest_to_footprint(every.vertices, self.vehicle, robot, p.max_polygons)
        tracks = ObstacleTracks.empty() if update is None else \
            self._tracks_of(every.ids, chosen, np.searchsorted(starts, first, side='right') - 1, update)
        return ScanResult(scan.stamp, obstacles=every.polygons(chosen), points_kept=len(valid),
                          dropped=beams.dropped, pieces=len(first), total=len(every.ids), laser_pose=laser,
                          tracks=tracks, noise=self.noise)

    def _measure_noise(self, points: np.ndarray, valid: np.ndarray, starts: np.ndarray) -> None:
        """Fold the noise across the surfaces (`range_noise_of`) of one scan in noise_interval into `noise`.

        What a user compares range_noise with: a band much narrower than the noise breaks walls
        into many pieces (docs/benchmarks.md, "`harsh` alone in the graph"). Averaged over
        noise_smoothing measurements.
        """
        if self._scans_to_noise > 0:
            self._scans_to_noise -= 1
            return
        self._scans_to_noise = self.params.noise_interval - 1
        measured = range_noise_of(points, valid, starts)
        if measured is not None:
            smoothing = self.params.noise_smoothing
            self.noise = measured if self.noise == 0 else self.noise + (measured - self.noise) / smoothing

    def _tracks_of(self, ids: np.ndarray, chosen: List[int], piece_cluster: np.ndarray,
                   update: TrackUpdate) -> ObstacleTracks:
        """Return the velocity of each published polygon of this scan's pieces whose object has one.

        The pieces come first among the memory's polygons; each takes its cluster's track.
        """
        chosen = np.asarray(chosen, dtype=int)
        fresh = chosen[chosen < len(piece_cluster)]
        row = update.track[piece_cluster[fresh]]
        fresh, row = fresh[row >= 0], row[row >= 0]
        t = self.tracker
        # One measurement gives a position, the second a first velocity.
        known = t.updates[row] >= 2
        fresh, row = fresh[known], row[known]
        return ObstacleTracks(ids=ids[fresh], positions=t.state[row, :2], velocities=t.state[row, 2:],
                              covariances=t.covariance[row, 2:, 2:], moving=t.moving[row])

    def _beam_directions(self, scan: LaserScanData):
        """Return the bearing of each beam and its unit direction (the same for every scan of a sensor)."""
        key = (scan.angle_min, scan.angle_increment, len(scan.ranges))
        if key != self._directions_key:
            bearings = scan.bearings
            directions = np.empty((len(bearings), 2))
            directions[:, 0], directions[:, 1] = np.cos(bearings), np.sin(bearings)
            self._directions_key, self._directions = key, (bearings, directions)
        return self._directions

    def _view(self, scan, beams, directions, valid, points, starts, first) -> ScanView:
        b = len(beams.ranges)
        beam_range = np.where(beams.valid, beams.ranges, np.nan)
        beam_point = np.full((b, 2), np.nan)
        beam_point[valid] = points
        cluster = np.full(b, -1)
        begins = np.zeros(len(valid), dtype=int)
        begins[starts] = 1
        cluster[valid] = begins.cumsum() - 1
        piece = np.full(b, -1)
        # A return shared by two pieces (a corner) is looked up as the later piece's (the pieces
        # come in beam order, each from its own first return).
        for_piece = np.zeros(len(valid), dtype=int)
        for_piece[first] = np.arange(len(first))
        piece[valid] = np.maximum.accumulate(for_piece) if len(valid) else for_piece
        return ScanView(angle_min=scan.angle_min, angle_increment=scan.angle_increment,
                        full_circle=scan.full_circle, range_min=scan.range_min,
                        range_max=scan.range_max, beam_range=beam_range,
                        beam_free=np.where(beams.no_return, scan.range_max, beam_range),
                        beam_direction=directions, beam_point=beam_point, beam_cluster=cluster,
                        beam_piece=piece, floor=self.params.breakpoint_distance,
                        min_incidence=self.params.breakpoint_min_incidence)


def seen_whole(view: ScanView, valid: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Whether the beam beside each end of each cluster saw past it (ended farther, or had no return).

    valid: the beams of the returns; starts, ends: each cluster's first return and the one after
    its last. An end at the edge of a partial field of view, or beside a beam without a reading,
    is not seen.
    """
    if not len(starts):
        return np.zeros(0, dtype=bool)
    beams = len(view.beam_range)
    # Both ends of every cluster at once: first ends, then last ends.
    own = np.concatenate([valid[starts], valid[ends - 1]])
    beside = own + np.repeat(_BEFORE_AFTER, len(starts))
    if view.full_circle:
        inside = True
        beside %= beams
    else:
        inside = (beside >= 0) & (beside < beams)
        beside = beside.clip(0, beams - 1)
    seen = inside & (view.beam_free[beside] > view.beam_range[own])
    return seen[:len(starts)] & seen[len(starts):]


_BEFORE_AFTER = np.array([-1, 1])


def clusters_in_odom(points: np.ndarray, starts: np.ndarray, ends: np.ndarray, laser: np.ndarray,
                     range_noise: float, angle_increment: float, whole: np.ndarray) -> Clusters:
    """Return the centroid, scatter and radius of each cluster of returns (laser frame, beam order) in odom.

    starts, ends: each cluster's first return and the one after its last.
    """
    if not len(starts):
        return Clusters(np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0), np.zeros(0, dtype=int), np.zeros(0),
                        whole)
    size = ends - starts
    owner = np.arange(len(starts)).repeat(size)
    centroid = np.add.reduceat(points, starts, axis=0) / size[:, None]
    d = points - centroid[owner]
    scatter = np.add.reduceat(d[:, :, None] * d[:, None, :], starts, axis=0) / size[:, None, None]
    radius = np.sqrt(np.maximum.reduceat(np.einsum('pi,pi->p', d, d), starts)) + range_noise
    c, s = math.cos(laser[2]), math.sin(laser[2])
    rotation = np.array([[c, -s], [s, c]])
    spacing = np.hypot(centroid[:, 0], centroid[:, 1]) * angle_increment
    return Clusters(centroid @ rotation.T + laser[:2], rotation @ scatter @ rotation.T, radius, size, spacing,
                    whole)


def range_noise_of(points: np.ndarray, valid: np.ndarray, starts: np.ndarray) -> Optional[float]:
    """Return the standard deviation of the noise across surfaces in one scan; None with too few returns to tell.

    `points` are the returns of the valid beams `valid` (beam indices), objects beginning at
    `starts` (indices into them). The middle return of three neighbouring beams of one object
    lies on the chord of the other two where the surface is flat, whatever the incidence; off
    it by the noise across the surface, sqrt(1.5) times its standard deviation. The median
    distance / 0.6745 is robust to the corners and edges among them.
    """
    object_of = np.zeros(len(valid), dtype=int)
    object_of[starts[1:]] = 1
    object_of = np.cumsum(object_of)
    middle = np.arange(1, len(valid) - 1)
    neighbours = (valid[middle + 1] - valid[middle - 1] == 2) & (object_of[middle - 1] == object_of[middle + 1])
    middle = middle[neighbours]
    if len(middle) < MIN_NOISE_SAMPLES:
        return None
    chord = points[middle + 1] - points[middle - 1]
    offset = points[middle] - points[middle - 1]
    across = np.abs(chord[:, 0] * offset[:, 1] - chord[:, 1] * offset[:, 0]) / np.maximum(np.hypot(*chord.T), 1e-12)
    return float(np.median(across) / 0.6745 / math.sqrt(1.5))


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


def footprint_distances(vertices: Ragged, vehicle: VehicleParams, pose: np.ndarray) -> np.ndarray:
    """Distance from the car's footprint at `pose` (x, y, yaw of base_link) to each convex polygon.

    The least of each polygon's vertices' distances to the rectangle and the rectangle's
    corners' to the polygon: exact for polygons apart from the car, 0 for one with a vertex
    inside it or around a corner.
    """
    if not len(vertices):
        return np.zeros(0)
    x, y, yaw = (float(c) for c in pose[:3])
    centre = np.array(vehicle.footprint_centre(x, y, yaw))
    heading = np.array([math.cos(yaw), math.sin(yaw)])
    to_box = np.minimum.reduceat(box_distance(vertices.flat, centre, heading,
                                              np.array([vehicle.length / 2, vehicle.width / 2])), vertices.start)
    to_corners = np.min([distances_to(vertices, corner) for corner in vehicle.footprint(x, y, yaw).vertices], axis=0)
    return np.maximum(np.minimum(to_box, to_corners), 0.0)


def nearest_to_footprint(vertices: Ragged, vehicle: VehicleParams, pose: np.ndarray, limit: int) -> List[int]:
    """Return the indices of the `limit` polygons nearest to the car's footprint, nearest first.

    Nearness to the footprint, not to base_link: a wall ahead of a long car's bumper is nearer
    than the walls beside its rear axle, however many pieces those make.
    """
    return np.argsort(footprint_distances(vertices, vehicle, pose), kind='stable')[:limit].tolist()
