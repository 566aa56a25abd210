"""Obstacles that outlive the scan that saw them, with ids that stay the same across scans.

The memory keeps the returns (in odom) of every obstacle, each with the time it was seen. A new
scan sorts each remembered return by what the scan says about its place:

- seen again: a new return lies on the same surface (within `reobserve_distance`); the old
  return is replaced by the new one, and the new piece that saw most of the obstacle inherits
  its id;
- contradicted: a beam passed through it and ended farther away; it is forgotten;
- out of view, occluded (behind a new return), or unknown (no valid return there): it is kept
  until it is older than `persistence_time` or farther than `persistence_radius` from the robot.

What is left of a remembered obstacle is split where returns were removed, rebuilt into
polygons from the current viewpoint where it changed, joined to a new piece that saw part of it
when the two lie on one straight line (a wall followed past the edge of the field of view stays
one polygon), and checked against the scan's free space: a remembered polygon that a beam of
this scan crosses before its return is dropped. So no polygon covers space the current scan
sees as free. Runs of fewer than `min_returns` returns are not kept (lone returns are mostly
mixed pixels at depth edges, which would otherwise linger as ghosts).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import List, Optional, Tuple

import numpy as np

from nmpcb_common.geometry import ConvexPolygon, wrap_angle
from nmpcb_perception.polygons import HALFPLANES, Polygons, Ragged, band_polygons, ray_entry
from nmpcb_perception.segmentation import expand_ranges, line_fit, unique_sorted
from nmpcb_perception.view import ScanView

# A beam that reaches a polygon within this of its return does not cross it.
_FREE_SPACE_SLACK = 1e-6  # m

KEEP, SEEN, FREE = 0, 1, 2


class TrackedPolygon:
    """One obstacle polygon in odom (vertices counter-clockwise), its stable id, and when last seen.

    The time is the newest one at which one of its returns was seen. `.polygon` is the shared
    ConvexPolygon (A, b, distances).
    """

    __slots__ = ('id', 'vertices', 'last_seen', '__dict__')

    def __init__(self, id: int, vertices: np.ndarray, last_seen: float):
        self.id = id
        self.vertices = vertices
        self.last_seen = last_seen

    @cached_property
    def polygon(self) -> ConvexPolygon:
        return ConvexPolygon(self.vertices)

    def __repr__(self) -> str:
        return f'TrackedPolygon(id={self.id}, vertices={len(self.vertices)}, last_seen={self.last_seen})'


@dataclass
class Obstacles:
    """Every obstacle polygon after a scan, in odom."""

    ids: np.ndarray           # (K,) stable integer ids
    vertices: Ragged          # counter-clockwise vertices
    halfplanes: np.ndarray    # (K, 6, 3) rows (a_x, a_y, b): a . y <= b (some may be redundant)
    last_seen: np.ndarray     # (K,) s

    def polygon(self, k: int) -> TrackedPolygon:
        return TrackedPolygon(int(self.ids[k]), self.vertices.polygon(k), float(self.last_seen[k]))

    def polygons(self, which: List[int]) -> List[TrackedPolygon]:
        """Return polygon(k) for each k of which."""
        flat = self.vertices.flat
        which = np.array(which, dtype=int)
        start, size = self.vertices.start[which].tolist(), self.vertices.size[which].tolist()
        return [TrackedPolygon(i, flat[a:a + n], t) for i, a, n, t in
                zip(self.ids[which].tolist(), start, size, self.last_seen[which].tolist())]


@dataclass
class _Tracks:
    """The remembered state, in odom.

    Returns grouped by obstacle (ordered along its line), and each obstacle's id and polygon.
    """

    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    stamp: np.ndarray = field(default_factory=lambda: np.zeros(0))
    owner: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    halfplanes: np.ndarray = field(default_factory=lambda: np.zeros((0, HALFPLANES, 3)))
    vertices: Polygons = field(default_factory=Polygons.empty)


@dataclass
class Shapes:
    """Polygons (laser frame) of groups of returns, built in one batch."""

    halfplanes: np.ndarray    # (K, 6, 3)
    vertices: Polygons
    spread: np.ndarray        # (K,) width of each group's returns across its line
    order: np.ndarray         # sorts the returns of each group along its line
    stray: np.ndarray         # (P,) returns farther than the spread from their group's polygon
    lone: np.ndarray          # source ids of the stray returns given polygons of their own


@dataclass
class MemoryStats:
    remembered_points: int = 0
    remembered_polygons: int = 0
    joined: int = 0                        # remembered runs joined to a new piece this scan
    dropped_crossing_free_space: int = 0   # remembered polygons a beam passed through, in total


def _rotation(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def _moved(h: np.ndarray, rotation: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """Halfplanes of polygons moved by y -> rotation y + shift."""
    out = np.empty_like(h)
    out[..., :2] = h[..., :2] @ rotation.T
    out[..., 2] = h[..., 2] + out[..., :2] @ shift
    return out


def _starts(owner: np.ndarray, count: int) -> Tuple[np.ndarray, np.ndarray]:
    """Start and size of each group in an owner-sorted array."""
    size = np.bincount(owner, minlength=count)
    return size.cumsum() - size, size


def group_bearing_span(points: np.ndarray, owner: np.ndarray, starts: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Smallest and largest bearing (rad) of each non-empty group's points, seen from the origin.

    starts: where each group begins in the owner-sorted points.
    """
    bearing = np.arctan2(points[:, 1], points[:, 0])
    ref = bearing[starts]
    rel = wrap_angle(bearing - ref[owner])
    return ref + np.minimum.reduceat(rel, starts), ref + np.maximum.reduceat(rel, starts)


def classify_points(points: np.ndarray, view: ScanView, reobserve: float) -> Tuple[np.ndarray, np.ndarray]:
    """Classify what the scan says about each remembered return (laser frame): KEEP, SEEN or FREE.

    For SEEN ones, also the piece of the new return on the same surface (-1 otherwise).
    """
    status = np.full(len(points), KEEP)
    rho = np.hypot(*points.T)
    bearing = np.arctan2(points[:, 1], points[:, 0])
    f = view.fractional_beam(bearing)
    in_view = ~np.isnan(f) & (rho >= view.range_min) & (rho <= view.range_max)
    if not in_view.any():
        return status, np.full(len(points), -1)
    b = view.beams
    f = np.where(in_view, f, 0.0)
    nearest = np.mod(np.rint(f).astype(int), b)
    below = np.mod(np.floor(f).astype(int), b)
    above = np.mod(below + 1, b) if view.full_circle else np.minimum(below + 1, b - 1)
    # Between two returns of one object, the surface is the segment joining them.
    q0 = view.beam_point[below]
    e = view.beam_point[above] - q0
    joined = (view.beam_cluster[below] >= 0) & (view.beam_cluster[below] == view.beam_cluster[above]) \
        & (above != below)
    dx, dy = np.cos(bearing), np.sin(bearing)
    with np.errstate(divide='ignore', invalid='ignore'):
        cross_de = dx * e[:, 1] - dy * e[:, 0]
        surface = (q0[:, 0] * e[:, 1] - q0[:, 1] * e[:, 0]) / cross_de
        cos_incidence = np.abs(cross_de) / np.hypot(*e.T)
    joined &= np.isfinite(surface) & (surface > 0)
    surface = np.where(joined, surface, view.beam_free[nearest])
    # The tolerance is across the surface; along a slanted beam it is longer.
    along = reobserve / np.maximum(np.where(joined, cos_incidence, 1.0), math.sin(view.min_incidence))
    known = in_view & ~np.isnan(surface)
    free = known & (rho < surface - along)
    has_return = joined | ~np.isnan(view.beam_range[nearest])
    seen = known & ~free & (rho <= surface + along) & has_return
    status[free] = FREE
    status[seen] = SEEN
    piece = np.where(joined, view.beam_piece[below], view.beam_piece[nearest])
    return status, np.where(seen, piece, -1)


def crosses_free_space(h: np.ndarray, vertices: Polygons, view: ScanView) -> np.ndarray:
    """For each polygon, whether a beam of the scan passes through it before its return.

    Polygons are in the laser frame (size 0: none, never crossing); a no-return beam counts
    within range_max. True too where the sensor sits inside the polygon.
    """
    crossed = np.zeros(len(vertices), dtype=bool)
    real = np.flatnonzero(vertices.size > 0)
    if not len(real):
        return crossed
    corners = vertices.corners[real]
    bearing = np.arctan2(corners[..., 1], corners[..., 0])
    ref = bearing[:, 0]
    rel = wrap_angle(bearing - ref[:, None])
    lo, hi = ref + rel.min(axis=1), ref + rel.max(axis=1)
    h = h[real]
    inside = np.all(h[..., 2] > 0, axis=1)
    which, beam = view.beam_windows(lo, hi)
    known = ~np.isnan(view.beam_free[beam])
    which, beam = which[known], beam[known]
    hit = ray_entry(h[which], view.beam_direction[beam], _FREE_SPACE_SLACK) < view.beam_free[beam]
    inside[which[hit]] = True
    crossed[real] = inside
    return crossed


def within_any(points: np.ndarray, circles: np.ndarray) -> np.ndarray:
    """Whether each point lies within any of the circles (m, 3: x, y, radius)."""
    inside = np.zeros(len(points), dtype=bool)
    lo, hi = circles[:, :2] - circles[:, 2:], circles[:, :2] + circles[:, 2:]
    # Only the points inside the circles' bounding box are measured against each circle.
    near = np.flatnonzero(np.all((points >= lo.min(axis=0)) & (points <= hi.max(axis=0)), axis=1))
    if len(near):
        gap = points[near, None, :] - circles[None, :, :2]
        inside[near] = np.any(np.einsum('pci,pci->pc', gap, gap) <= circles[:, 2] ** 2, axis=1)
    return inside


class ObstacleMemory:
    def __init__(self, persistence_time: float, persistence_radius: float, reobserve_distance: float,
                 min_returns: int, band: float, thickness: float):
        self.persistence_time = persistence_time
        self.persistence_radius = persistence_radius
        self.reobserve_distance = reobserve_distance
        self.min_returns = min_returns
        self.band = band
        self.thickness = thickness
        self._tracks = _Tracks()
        self._next_id = 0
        self.stats = MemoryStats()

    def clear(self) -> None:
        self._tracks = _Tracks()

    def _new_ids(self, n: int) -> np.ndarray:
        ids = np.arange(self._next_id, self._next_id + n)
        self._next_id += n
        return ids

    def build(self, points: np.ndarray, owner: np.ndarray, count: int, view: ScanView,
              source: Optional[np.ndarray] = None) -> Shapes:
        """Polygons of groups of returns (laser frame, contiguous and owner-sorted).

        Each is the band behind its group's returns, clipped to the cone of their bearings
        widened by half a beam spacing, so that no neighbouring beam enters it.

        A return that its group's polygon would leave far away (see `stray`) and that has a
        source id (>= 0 in `source`) gets a polygon of its own, appended after the groups'; the
        ids of those returns are `Shapes.lone`.
        """
        if count == 0:
            return Shapes(np.zeros((0, HALFPLANES, 3)), Polygons.empty(), np.zeros(0),
                          np.zeros(0, dtype=int), np.zeros(0, dtype=bool), np.zeros(0, dtype=int))
        starts, size = _starts(owner, count)
        fit = line_fit(points, owner, starts, size)
        lo, hi = group_bearing_span(points, owner, starts)
        half_beam = 0.5 * view.angle_increment
        lo, hi = lo - half_beam, hi + half_beam
        # A return's nearest point on the front face is straight behind it; where that lies
        # outside the cone (a surface seen edge-on, its end return well in front of the face),
        # the polygon starts far from the return.
        foot = points + (fit.s_hi[owner] - fit.offset)[:, None] * fit.normal[owner]
        rel = wrap_angle(np.arctan2(foot[:, 1], foot[:, 0]) - lo[owner])
        stray = (rel < 0) | (rel > (hi - lo)[owner])
        lone, lone_points = self._lone_returns(points, stray, source)
        if len(lone):
            # A lone return's polygon: the band straight behind it, across its own beam.
            radial = lone_points / np.hypot(*lone_points.T)[:, None]
            bearing = np.arctan2(lone_points[:, 1], lone_points[:, 0])
            zero = np.zeros(len(lone))
            h, vertices = band_polygons(
                np.vstack([fit.mean, lone_points]), np.vstack([fit.normal, radial]),
                np.concatenate([fit.s_hi, zero]), np.concatenate([fit.u_lo, zero]),
                np.concatenate([fit.u_hi, zero]), np.concatenate([lo, bearing - half_beam]),
                np.concatenate([hi, bearing + half_beam]), self.thickness, 0.5 * self.thickness)
        else:
            h, vertices = band_polygons(fit.mean, fit.normal, fit.s_hi, fit.u_lo, fit.u_hi, lo, hi,
                                        self.thickness, 0.5 * self.thickness)
        return Shapes(h, vertices, fit.s_hi - fit.s_lo, np.lexsort((fit.along, owner)), stray, lone)

    @staticmethod
    def _lone_returns(points: np.ndarray, stray: np.ndarray, source: Optional[np.ndarray]):
        """Source ids and points of the stray returns that get a polygon of their own, one each.

        A return shared by two pieces may be stray in both.
        """
        if source is None:
            return np.zeros(0, dtype=int), np.zeros((0, 2))
        candidates = np.flatnonzero(stray & (source >= 0))
        if not len(candidates):
            return np.zeros(0, dtype=int), np.zeros((0, 2))
        ids, first = np.unique(source[candidates], return_index=True)
        return ids, points[candidates[first]]

    def update(self, points: np.ndarray, owner: np.ndarray, count: int, view: ScanView,
               laser: np.ndarray, robot_xy: np.ndarray, stamp: float,
               forget: Optional[np.ndarray] = None) -> Obstacles:
        """Fold this scan's straight pieces into the memory, and return every obstacle polygon.

        The pieces are returns in the laser frame, grouped by piece in beam order. `forget`:
        circles (m, 3: x, y, radius in odom) where remembered returns are forgotten whatever
        the scan says of them (where moving obstacles were); they still pass their ids on.
        """
        tracks = self._tracks
        rotation = _rotation(laser[2])
        local = (tracks.points - laser[:2]) @ rotation

        # Which remembered returns survive this scan, and which new piece saw them again.
        alive = (stamp - tracks.stamp <= self.persistence_time) & \
            (np.hypot(*(tracks.points - robot_xy).T) <= self.persistence_radius)
        if forget is not None and len(forget) and len(tracks.points):
            alive &= ~within_any(tracks.points, forget)
        status, seen_by = classify_points(local, view, self.reobserve_distance)
        removed = ~alive | (status != KEEP)
        seen = status == SEEN
        width = max(count, 1)
        pair, first_vote = unique_sorted(tracks.owner[seen] * width + seen_by[seen])
        votes = np.diff(first_vote, append=int(seen.sum()))
        vote_track, vote_piece = pair // width, pair % width
        piece_id = self._inherited_ids(tracks.ids, vote_track, vote_piece, votes, count)

        # What is left of each remembered track: runs of kept returns between removed ones.
        kept = np.flatnonzero(~removed)
        run_start = np.ones(len(kept), dtype=bool)
        run_start[1:] = (tracks.owner[kept[1:]] != tracks.owner[kept[:-1]]) | (np.diff(kept) > 1)
        run_count = int(run_start.sum())
        r_start, r_size = _starts(np.cumsum(run_start) - 1, run_count)
        run_track = tracks.owner[kept[run_start]]
        run_points, run_stamp = local[kept], tracks.stamp[kept]
        changed = np.bincount(tracks.owner[removed], minlength=len(tracks.ids))[run_track] > 0
        rebuilt = np.flatnonzero(changed)
        p_start, p_size = _starts(owner, count)
        join_run, join_piece = self._join_candidates(points, p_start, p_size, run_points, r_start,
                                                     r_size, run_track, vote_track, vote_piece, view)

        # One batch of polygons: new pieces, then remembered runs that changed, then the joins.
        n_fresh = len(points)
        rb_idx, rb_own = expand_ranges(r_start[rebuilt], r_start[rebuilt] + r_size[rebuilt] - 1)
        jp_idx, jp_own = expand_ranges(p_start[join_piece], p_start[join_piece] + p_size[join_piece] - 1)
        jr_idx, jr_own = expand_ranges(r_start[join_run], r_start[join_run] + r_size[join_run] - 1)
        join_first = count + len(rebuilt)
        source = np.concatenate([np.arange(n_fresh), rb_idx + n_fresh, jp_idx, jr_idx + n_fresh])
        group = np.concatenate([owner, rb_own + count, jp_own + join_first, jr_own + join_first])
        grouped = np.argsort(group, kind='stable')
        source, group = source[grouped], group[grouped]
        total = join_first + len(join_run)
        # A new return its piece's polygon leaves uncovered gets a polygon of its own.
        pool_points = np.concatenate([points, run_points])
        shapes = self.build(pool_points[source], group, total, view,
                            source=np.where(group < count, source, -1))
        strays = shapes.lone

        # Remembered runs keep their old polygon unless they changed. Any run or join that a beam
        # of this scan passes through is dropped; a join must also cover the piece's returns.
        unchanged = np.flatnonzero(~changed)
        run_order = np.argsort(np.concatenate([unchanged, rebuilt]), kind='stable')
        shift = -laser[:2] @ rotation
        run_h = np.concatenate([_moved(tracks.halfplanes[run_track[unchanged]], rotation.T, shift),
                                shapes.halfplanes[count:join_first]])[run_order]
        run_v = tracks.vertices.take(run_track[unchanged]).mapped(rotation.T, shift) \
            .concat(shapes.vertices.take(slice(count, join_first))).take(run_order)
        join_v = shapes.vertices.take(slice(join_first, total))
        crossed = crosses_free_space(np.concatenate([run_h, shapes.halfplanes[join_first:total]]),
                                     run_v.concat(join_v), view)
        run_ok = (run_v.size > 0) & ~crossed[:run_count]
        self.stats.dropped_crossing_free_space += int(((run_v.size > 0) & crossed[:run_count]).sum())
        join_ok = (shapes.spread[join_first:] <= self.band) & (join_v.size > 0) & ~crossed[run_count:]
        leaves_stray = shapes.stray & (source < n_fresh) & (group >= join_first)
        join_ok[group[leaves_stray] - join_first] = False
        joined_piece, joined_run = self._choose_joins(join_piece, join_run, join_ok, count, run_count)

        # The new memory: every new piece (as its join, where it joined a run), the runs left
        # standing, and the lone strays. A run keeps its track's id unless a new piece took it;
        # then the largest run of that track keeps it and the others get new ids.
        standing = np.flatnonzero(run_ok & ~joined_run & (r_size >= self.min_returns))
        standing = standing[np.argsort(-r_size[standing], kind='stable')]
        piece_group = np.where(joined_piece >= 0, join_first + joined_piece, np.arange(count))
        g_start, g_size = _starts(group, total)
        sorted_source = source[shapes.order]
        piece_idx, piece_own = expand_ranges(g_start[piece_group],
                                             g_start[piece_group] + g_size[piece_group] - 1)
        run_idx, run_own = expand_ranges(r_start[standing], r_start[standing] + r_size[standing] - 1)
        pool_stamp = np.concatenate([np.full(n_fresh, stamp), run_stamp])
        new_source = np.concatenate([sorted_source[piece_idx], run_idx + n_fresh, strays])
        new_owner = np.concatenate([piece_own, run_own + count,
                                    np.arange(len(strays)) + count + len(standing)])
        ids = np.concatenate([piece_id, self._run_ids(tracks.ids[run_track[standing]], piece_id),
                              self._new_ids(len(strays))]).astype(int)
        lone = slice(total, total + len(strays))
        h = np.concatenate([shapes.halfplanes[piece_group], run_h[standing], shapes.halfplanes[lone]])
        vertices = shapes.vertices.take(piece_group).concat(run_v.take(standing), shapes.vertices.take(lone)) \
            .mapped(rotation, laser[:2])

        new_stamp = pool_stamp[new_source]
        obstacles = Obstacles(ids=ids, vertices=vertices.ragged(),
                              halfplanes=_moved(h, rotation, laser[:2]),
                              last_seen=np.maximum.reduceat(new_stamp, _starts(new_owner, len(ids))[0])
                              if len(ids) else np.zeros(0))
        self._tracks = _Tracks(points=pool_points[new_source] @ rotation.T + laser[:2], stamp=new_stamp,
                               owner=new_owner, ids=ids, halfplanes=obstacles.halfplanes,
                               vertices=vertices)
        self.stats.joined = int(joined_run.sum())
        self.stats.remembered_points = len(run_idx)
        self.stats.remembered_polygons = len(standing)
        return obstacles

    def _inherited_ids(self, track_ids, vote_track, vote_piece, votes, count) -> np.ndarray:
        """Each new piece's id: that of the remembered track it saw most of, most votes first.

        Each track passes its id to one piece; new ids for the rest.
        """
        heir_track = {}   # piece: the track whose id it takes
        has_heir = set()
        order = np.argsort(-votes, kind='stable')
        for t, p in zip(vote_track[order].tolist(), vote_piece[order].tolist()):
            if t not in has_heir and p not in heir_track:
                has_heir.add(t)
                heir_track[p] = t
        piece_id = np.full(count, -1)
        if heir_track:
            piece_id[list(heir_track)] = track_ids[list(heir_track.values())]
        new = piece_id < 0
        piece_id[new] = self._new_ids(int(new.sum()))
        return piece_id

    def _run_ids(self, track_ids: np.ndarray, taken: np.ndarray) -> np.ndarray:
        used = set(taken.tolist())
        ids = []
        for track_id in track_ids.tolist():
            if track_id in used:
                track_id = self._next_id
                self._next_id += 1
            used.add(track_id)
            ids.append(track_id)
        return np.array(ids, dtype=int)

    @staticmethod
    def _choose_joins(join_piece, join_run, join_ok, count, run_count):
        """Each piece and each run joins at most once: the closest pairs first (they come sorted).

        Returns, per piece, its join's index (-1: none), and per run whether it joined.
        """
        joined_piece = [-1] * count
        joined_run = [False] * run_count
        ok = np.flatnonzero(join_ok)
        for c, p, r in zip(ok.tolist(), join_piece[ok].tolist(), join_run[ok].tolist()):
            if joined_piece[p] < 0 and not joined_run[r]:
                joined_piece[p], joined_run[r] = c, True
        return np.array(joined_piece, dtype=int), np.array(joined_run, dtype=bool)

    @staticmethod
    def _join_candidates(points, p_start, p_size, run_points, r_start, r_size, run_track,
                         vote_track, vote_piece, view: ScanView) -> Tuple[np.ndarray, np.ndarray]:
        """(run, piece) pairs worth joining, closest first.

        The piece saw part of the run's track, and an end of one lies within a neighbour gap of
        an end of the other.
        """
        none = np.zeros(0, dtype=int)
        if not len(vote_track) or not len(r_start):
            return none, none
        by_track = np.argsort(vote_track, kind='stable')
        lo = np.searchsorted(vote_track[by_track], run_track, side='left')
        hi = np.searchsorted(vote_track[by_track], run_track, side='right')
        which, run = expand_ranges(lo, hi - 1)
        piece = vote_piece[by_track[which]]
        if not len(run):
            return none, none
        # (first or last, pair, x or y), and each end of the piece against each end of the run.
        ends_p = points[np.array([p_start[piece], p_start[piece] + p_size[piece] - 1])]
        ends_r = run_points[np.array([r_start[run], r_start[run] + r_size[run] - 1])]
        apart = ends_p[:, None] - ends_r[None]
        gap = np.hypot(apart[..., 0], apart[..., 1]).reshape(4, -1).min(axis=0)
        near = np.hypot(ends_p[..., 0], ends_p[..., 1]).min(axis=0)
        close = np.flatnonzero(gap <= view.neighbour_gap(near))
        close = close[np.argsort(gap[close], kind='stable')]
        return run[close], piece[close]
