"""Objects followed from scan to scan: a constant-velocity Kalman filter on each one's centroid.

An object is one cluster of the scan's segmentation (the returns between two breakpoints),
not a polygon: split-and-merge cuts a walker's arc into two or three straight pieces whose
polygons, and so their ids, come and go as it turns, while the cluster stays one. Each scan:

Objects are tracked with at least `min_returns` returns (fewer are mostly mixed pixels and
clutter, whose centroids jump) and no larger than `max_object_size`; their centroids are
measurements only when they are seen whole: at each end the neighbouring beam saw past them
(it ended farther away, or nothing was there). Where something
in front hides an end, or the end is the field of view's, what is visible of the object slides
along it as the occluder or the car moves, and its centroid with it: a wall behind a walker
would seem to walk along with the walker's shadow. Larger objects are structure (walls, cars
parked), whose visible part changes with the viewpoint; they are not tracked and stay static.

1. every track is predicted to the scan's stamp (state x, y, vx, vy in odom; white
   acceleration of `acceleration_noise`);
2. each cluster's centroid goes to the nearest predicted track within `association_distance`,
   nearest pairs first, one to one; a whole cluster left over starts a track;
3. the tracks matched to whole clusters are updated. The centroid's noise is `measurement_noise`, plus the
   beam spacing at the object's range (a return may come or go at either end from one scan
   to the next), plus `spread_noise` times the spread of the cluster's returns in each
   direction (what a partial view hides or shows of an object moves its centroid along it);
4. a matched track is judged moving when its speed, less `moving_confidence` standard
   deviations (along its velocity), reaches `moving_speed`, and static again when that falls
   below `static_speed` (hysteresis). A track not seen keeps its judgement while it coasts,
   and is dropped `track_timeout` after it was last seen.

Each track remembers where its returns lay in its last `footprint_history` scans (centroid and
radius): where a moving track's returns were is where a static memory would leave ghosts.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nmpcb_common.params import param


@dataclass(frozen=True)
class TrackingParams:
    enabled: bool = param(True, '',
                          'track obstacles across scans: publish their velocities on obstacles/tracks and keep '
                          'moving ones out of the memory (off: every obstacle is static, as before tracking)')
    min_returns: int = param(3, '', 'objects (clusters of returns) with fewer returns are not tracked')
    max_object_size: float = param(1.5, 'm',
                                   'objects (clusters of returns) wider than this are structure: never tracked, '
                                   'always static')
    association_distance: float = param(0.5, 'm',
                                        'farthest a cluster centroid may lie from a track\'s predicted one and be '
                                        'its next measurement')
    acceleration_noise: float = param(1.0, 'm/s^2',
                                      'standard deviation of the white acceleration of the constant-velocity model')
    measurement_noise: float = param(0.1, 'm', 'standard deviation of a centroid measurement, in each direction')
    spread_noise: float = param(1.0, '',
                                'the centroid\'s standard deviation grows by this times the spread (standard '
                                'deviation) of its cluster\'s returns in each direction: partial views shift it')
    initial_speed_noise: float = param(1.5, 'm/s', 'standard deviation of a new track\'s velocity (it starts at 0)')
    moving_speed: float = param(0.4, 'm/s',
                                'a track whose speed, less moving_confidence standard deviations, reaches this is '
                                'moving')
    static_speed: float = param(0.2, 'm/s',
                                'a moving track whose speed, less moving_confidence standard deviations, falls below'
                                ' this is static again')
    moving_confidence: float = param(2.0, '', 'standard deviations of speed subtracted before it is compared')
    track_timeout: float = param(0.5, 's', 'a track not seen for this long is dropped')
    footprint_history: int = param(10, '',
                                   'scans of footprints (where its returns lay) a track keeps: once moving, the '
                                   'memory forgets its returns there')

    def __post_init__(self):
        for name in ('max_object_size', 'association_distance', 'acceleration_noise', 'measurement_noise',
                     'initial_speed_noise'):
            if not getattr(self, name) > 0:
                raise ValueError(f'tracking.{name} must be positive, got {getattr(self, name)}')
        for name in ('spread_noise', 'moving_confidence', 'track_timeout', 'static_speed'):
            if not getattr(self, name) >= 0:
                raise ValueError(f'tracking.{name} must be >= 0, got {getattr(self, name)}')
        if not self.static_speed <= self.moving_speed:
            raise ValueError('tracking.static_speed must not exceed tracking.moving_speed (hysteresis)')
        if self.min_returns < 1:
            raise ValueError('tracking.min_returns must be >= 1')
        if self.footprint_history < 1:
            raise ValueError('tracking.footprint_history must be >= 1')


class Clusters(NamedTuple):
    """One scan's objects, measured in odom."""

    centroids: np.ndarray     # (n, 2)
    scatter: np.ndarray       # (n, 2, 2) covariance of each cluster's returns about its centroid
    radii: np.ndarray         # (n,) farthest return from the centroid, plus the range noise
    returns: np.ndarray       # (n,) how many
    spacing: np.ndarray       # (n,) distance between neighbouring beams at the cluster's range
    whole: np.ndarray         # (n,) bool: at each end the neighbouring beam saw past the cluster


class TrackUpdate(NamedTuple):
    track: np.ndarray         # (n,) per cluster: its track's row in Tracker's arrays after this scan; -1: none
    zones: np.ndarray         # (m, 3) centre x, y and radius of the footprints of moving tracks, before this scan


_H = np.hstack([np.eye(2), np.zeros((2, 2))])


class Tracker:
    """The tracks, as arrays with one row per track (all predicted to the last stamp)."""

    def __init__(self, params: TrackingParams = TrackingParams()):
        self.params = params
        self._last_transition = (None, None, None)
        self.reset()

    def reset(self) -> None:
        h = self.params.footprint_history
        self.state = np.zeros((0, 4))             # x, y, vx, vy
        self.covariance = np.zeros((0, 4, 4))
        self.moving = np.zeros(0, dtype=bool)
        self.updates = np.zeros(0, dtype=int)     # measurements taken
        self.last_seen = np.zeros(0)
        self.footprints = np.zeros((0, h, 3))     # newest first; NaN where none yet
        self.stamp = -np.inf

    def __len__(self) -> int:
        return len(self.state)

    def update(self, clusters: Clusters, stamp: float) -> TrackUpdate:
        """Fold one scan's clusters in (their stamp no older than the last)."""
        self._predict(stamp)
        p = self.params
        trackable = (clusters.returns >= p.min_returns) & (2 * clusters.radii <= p.max_object_size)
        track = np.full(len(trackable), -1)
        track[trackable] = self._associate(clusters.centroids[trackable])
        # A track's object partly hidden is still where its returns lie, but its centroid is no measurement.
        matched = track >= 0
        measured = matched & clusters.whole
        rows = track[measured]
        noise = self._measurement_noise(clusters)
        self._correct(rows, clusters.centroids[measured], noise[measured])
        self._judge(rows)
        zones = self.footprints[self.moving].reshape(-1, 3)
        zones = zones[~np.isnan(zones[:, 2])]
        seen = track[matched]
        footprints = self.footprints[seen]
        footprints[:, 1:] = footprints[:, :-1]
        footprints[:, 0, :2] = clusters.centroids[matched]
        footprints[:, 0, 2] = clusters.radii[matched]
        self.footprints[seen] = footprints
        self.last_seen[seen] = stamp
        fresh = np.flatnonzero(trackable & clusters.whole & ~matched)
        track[fresh] = self._start(clusters.centroids[fresh], noise[fresh], clusters.radii[fresh], stamp)
        kept = stamp - self.last_seen <= self.params.track_timeout
        if not kept.all():
            renumber = np.append(np.cumsum(kept) - 1, -1)
            track = renumber[track]
            self._keep(kept)
        return TrackUpdate(track, zones)

    def _predict(self, stamp: float) -> None:
        dt = stamp - self.stamp if np.isfinite(self.stamp) else 0.0
        self.stamp = stamp
        if not len(self) or dt <= 0:
            return
        f, q = self._transition(dt)
        self.state = self.state @ f.T
        self.covariance = f @ self.covariance @ f.T + q

    def _transition(self, dt: float):
        """Return the transition and process noise of a step of dt."""
        # Scans mostly come at a steady rate: the last step's matrices are often this one's.
        if self._last_transition[0] == dt:
            return self._last_transition[1:]
        f = np.eye(4)
        f[0, 2] = f[1, 3] = dt
        q_axis = self.params.acceleration_noise ** 2 * np.array([[dt ** 4 / 4, dt ** 3 / 2], [dt ** 3 / 2, dt ** 2]])
        q = np.zeros((4, 4))
        q[np.ix_([0, 2], [0, 2])] = q[np.ix_([1, 3], [1, 3])] = q_axis
        self._last_transition = (dt, f, q)
        return f, q

    def _associate(self, centroids: np.ndarray) -> np.ndarray:
        """Each cluster's track (-1: none): the nearest pairs within the gate first, one to one."""
        track = np.full(len(centroids), -1)
        if not len(self) or not len(centroids):
            return track
        gap = np.hypot(*(centroids[:, None, :] - self.state[None, :, :2]).transpose(2, 0, 1))
        cluster, candidate = np.nonzero(gap <= self.params.association_distance)
        order = np.argsort(gap[cluster, candidate], kind='stable')
        taken = set()
        for c, t in zip(cluster[order].tolist(), candidate[order].tolist()):
            if track[c] < 0 and t not in taken:
                track[c] = t
                taken.add(t)
        return track

    def _correct(self, rows: np.ndarray, z: np.ndarray, noise: np.ndarray) -> None:
        if not len(rows):
            return
        cov = self.covariance[rows]
        s = cov[:, :2, :2] + noise
        gain = cov[:, :, :2] @ np.linalg.inv(s)
        self.state[rows] += (gain @ (z - self.state[rows, :2])[:, :, None])[:, :, 0]
        cov = cov - gain @ cov[:, :2, :]
        self.covariance[rows] = 0.5 * (cov + cov.transpose(0, 2, 1))
        self.updates[rows] += 1

    def _measurement_noise(self, clusters: Clusters) -> np.ndarray:
        """Return the covariance (n, 2, 2) of each cluster's centroid."""
        p = self.params
        isotropic = p.measurement_noise ** 2 + clusters.spacing ** 2
        return isotropic[:, None, None] * np.eye(2) + p.spread_noise ** 2 * clusters.scatter

    def _judge(self, rows: np.ndarray) -> None:
        """Judge the tracks just measured moving or static, with hysteresis."""
        if not len(rows):
            return
        p = self.params
        v = self.state[rows, 2:]
        speed = np.hypot(*v.T)
        direction = v / np.maximum(speed, 1e-9)[:, None]
        pv = self.covariance[rows, 2:, 2:]
        sigma = np.sqrt(np.einsum('ni,nij,nj->n', direction, pv, direction))
        low = speed - p.moving_confidence * sigma
        self.moving[rows] = np.where(self.moving[rows], low >= p.static_speed, low >= p.moving_speed)

    def _start(self, centroids: np.ndarray, noise: np.ndarray, radii: np.ndarray, stamp: float) -> np.ndarray:
        """Start a track at each centroid, at rest as far as it knows; returns their rows."""
        p = self.params
        n = len(centroids)
        first = len(self)
        if not n:
            return np.zeros(0, dtype=int)
        cov = np.zeros((n, 4, 4))
        cov[:, :2, :2] = noise
        cov[:, 2, 2] = cov[:, 3, 3] = p.initial_speed_noise ** 2
        footprints = np.full((n, p.footprint_history, 3), np.nan)
        footprints[:, 0] = np.column_stack([centroids, radii])
        self.state = np.vstack([self.state, np.column_stack([centroids, np.zeros((n, 2))])])
        self.covariance = np.concatenate([self.covariance, cov])
        self.moving = np.concatenate([self.moving, np.zeros(n, dtype=bool)])
        self.updates = np.concatenate([self.updates, np.ones(n, dtype=int)])
        self.last_seen = np.concatenate([self.last_seen, np.full(n, stamp)])
        self.footprints = np.concatenate([self.footprints, footprints])
        return np.arange(first, first + n)

    def _keep(self, kept: np.ndarray) -> None:
        self.state, self.covariance, self.moving = self.state[kept], self.covariance[kept], self.moving[kept]
        self.updates, self.last_seen, self.footprints = self.updates[kept], self.last_seen[kept], self.footprints[kept]
