"""The ordered chain of returns of one scan, cut into objects and then into straight pieces.

1. Adaptive breakpoints (Borges & Aldon 2004, the rule obstacle_detector uses in the form
   d_max = c0 + r * k): neighbouring returns belong to one object when their gap is below
   `c0 + r sin(dphi) / sin(lambda - dphi)`, the gap a surface seen at the shallowest accepted
   incidence `lambda` would leave, plus a floor `c0`.
2. Split-and-merge (iterative end-point fit) of each object's chain: a piece is split at the
   return farthest from its chord until its returns lie within a band of width `range_noise`
   about their least-squares line; neighbouring pieces that together still fit are merged.

Every step is vectorised over all pieces of the scan at once.
"""
from __future__ import annotations

from typing import NamedTuple, Tuple

import numpy as np


def breakpoint_threshold(ranges: np.ndarray, bearing_gaps: np.ndarray, floor: float,
                         min_incidence: float) -> np.ndarray:
    """Largest gap (m) between neighbouring returns of one surface, per neighbour pair."""
    with np.errstate(divide='ignore', invalid='ignore'):
        grow = ranges * np.sin(bearing_gaps) / np.sin(min_incidence - bearing_gaps)
    # Beams farther apart than the incidence limit cannot see one surface in between.
    return np.where(bearing_gaps < min_incidence, floor + grow, -np.inf)


def cluster_starts(points: np.ndarray, ranges: np.ndarray, bearings: np.ndarray,
                   apart: np.ndarray, floor: float, min_incidence: float) -> np.ndarray:
    """Index of the first return of each object.

    points (N, 2) in the laser frame, in beam order; apart (N-1,) marks neighbour pairs that no
    surface may join whatever their gap (a beam between them saw through, or too many beams
    between them gave nothing).
    """
    if len(points) == 0:
        return np.zeros(0, dtype=int)
    gaps = np.hypot(*np.diff(points, axis=0).T)
    limit = breakpoint_threshold(np.minimum(ranges[:-1], ranges[1:]), np.diff(bearings), floor,
                                 min_incidence)
    breaks = (gaps > limit) | apart
    return np.concatenate([[0], np.flatnonzero(breaks) + 1])


def expand_ranges(first: np.ndarray, last: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Return indices first[k]..last[k] (inclusive) of every range, concatenated, and each one's range."""
    if not len(first):
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    counts = last - first + 1
    ends = counts.cumsum()
    total = int(ends[-1])
    return np.arange(total) + (first - ends + counts).repeat(counts), np.arange(len(first)).repeat(counts)


def unique_sorted(values: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Return the distinct values, ascending, and where each first occurs in the sorted values.

    np.unique does the same several times slower on arrays this small.
    """
    ordered = np.sort(values)
    new = np.empty(len(ordered), dtype=bool)
    new[:1] = True
    np.not_equal(ordered[1:], ordered[:-1], out=new[1:])
    return ordered[new], new.nonzero()[0]


class LineFit(NamedTuple):
    mean: np.ndarray        # (K, 2)
    normal: np.ndarray      # (K, 2) unit, pointing away from the origin (the sensor)
    along: np.ndarray       # (P,) position of each point along its group's line
    offset: np.ndarray      # (P,) position of each point along its group's normal
    u_lo: np.ndarray        # (K,) extent of each group along its line
    u_hi: np.ndarray
    s_lo: np.ndarray        # (K,) extent of each group along its normal
    s_hi: np.ndarray


def line_fit(points: np.ndarray, owner: np.ndarray, starts: np.ndarray, sizes: np.ndarray) -> LineFit:
    """Least-squares line of each group of points (groups contiguous and sorted by owner, non-empty).

    starts, sizes: where each group begins, and its number of points. A lone point (or
    coincident points) gets the radial direction as its normal.
    """
    mean = np.add.reduceat(points, starts, axis=0) / sizes[:, None]
    d = points - mean[owner]
    sxx = np.add.reduceat(d[:, 0] ** 2, starts)
    syy = np.add.reduceat(d[:, 1] ** 2, starts)
    sxy = np.add.reduceat(d[:, 0] * d[:, 1], starts)
    angle = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    normal = np.empty((len(angle), 2))
    normal[:, 0] = -np.sin(angle)
    normal[:, 1] = np.cos(angle)
    lone = sxx + syy <= 1e-18
    radial = mean / np.maximum(np.hypot(*mean.T), 1e-12)[:, None]
    normal[lone] = radial[lone]
    normal[(normal * mean).sum(axis=1) < 0] *= -1
    n = normal[owner]
    s = d[:, 0] * n[:, 0] + d[:, 1] * n[:, 1]
    u = d[:, 0] * n[:, 1] - d[:, 1] * n[:, 0]
    return LineFit(mean, normal, u, s, np.minimum.reduceat(u, starts), np.maximum.reduceat(u, starts),
                   np.minimum.reduceat(s, starts), np.maximum.reduceat(s, starts))


# The products x x, x y, y y of the means that make the central moments from the raw ones.
_FIRST_FACTOR, _SECOND_FACTOR = np.array([0, 0, 1]), np.array([0, 1, 1])


class _Chain:
    """Prefix sums of one scan's returns, for the least-squares line of any index range."""

    def __init__(self, points: np.ndarray):
        # Contiguous coordinates: gathering from them is cheaper than from the rows of points.
        self.x, self.y = x, y = points[:, 0].copy(), points[:, 1].copy()
        moments = np.empty((len(points) + 1, 5))
        moments[0] = 0.0
        moments[1:, 0], moments[1:, 1], moments[1:, 2], moments[1:, 3], moments[1:, 4] = x, y, x * x, x * y, y * y
        self.prefix = moments.cumsum(axis=0)

    def spread(self, first: np.ndarray, last: np.ndarray):
        """Width across its least-squares line of each range first..last (inclusive).

        It comes with the gathered indices, their range, each range's first gathered index, and
        the gathered coordinates.
        """
        count = last - first + 1
        m = (self.prefix[last + 1] - self.prefix[first]) / count[:, None]
        # Central second moments xx, xy, yy.
        c = m[:, 2:] - m[:, _FIRST_FACTOR] * m[:, _SECOND_FACTOR]
        angle = 0.5 * np.arctan2(2 * c[:, 1], c[:, 0] - c[:, 2])
        ends = count.cumsum()
        starts = ends - count
        owner = np.arange(len(first)).repeat(count)
        idx = np.arange(int(ends[-1])) + (first - starts).repeat(count)
        x, y = self.x[idx], self.y[idx]
        s = np.cos(angle)[owner] * (y - m[:, 1][owner]) - np.sin(angle)[owner] * (x - m[:, 0][owner])
        return np.maximum.reduceat(s, starts) - np.minimum.reduceat(s, starts), idx, owner, starts, x, y


def split_and_merge(points: np.ndarray, starts: np.ndarray, band: float) -> Tuple[np.ndarray, np.ndarray]:
    """Straight pieces (first, last inclusive indices into points) of the chains that begin at `starts`.

    Neighbouring pieces share their end return, so a corner belongs to both sides.
    """
    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    chain = _Chain(points)
    first = np.asarray(starts, dtype=int)
    last = np.empty_like(first)
    last[:-1] = first[1:] - 1
    last[-1:] = n - 1
    done_first, done_last = [], []
    while len(first):
        spread, idx, owner, group_start, x, y = chain.spread(first, last)
        straight = (last - first < 2) | (spread <= band)
        done_first.append(first[straight])
        done_last.append(last[straight])
        split = (~straight).nonzero()[0]
        if not len(split):
            break
        # Split at the return farthest from the chord (the ends lie on it, so never win), the
        # first such return where several are.
        ax, ay = chain.x[first], chain.y[first]
        chord_x, chord_y = (chain.x[last] - ax)[owner], (chain.y[last] - ay)[owner]
        dist = np.abs(chord_x * (y - ay[owner]) - chord_y * (x - ax[owner]))
        hits = np.flatnonzero(dist == np.maximum.reduceat(dist, group_start)[owner])
        farthest = idx[hits[np.searchsorted(owner[hits], split)]]
        first, last = np.concatenate([first[split], farthest]), np.concatenate([farthest, last[split]])
    first = np.concatenate(done_first)
    last = np.concatenate(done_last)
    order = np.argsort(first, kind='stable')
    return _merge(chain, first[order], last[order], band)


def _merge(chain: _Chain, first: np.ndarray, last: np.ndarray, band: float):
    """Merge neighbouring pieces of one chain while their union still fits the band, best first."""
    while len(first) > 1:
        joined = last[:-1] == first[1:]
        if not joined.any():
            break
        candidates = np.flatnonzero(joined)
        # The spread of each pair of neighbours, with no pair before the first and after the last.
        padded = np.full(len(first) + 1, np.inf)
        padded[candidates + 1] = chain.spread(first[candidates], last[candidates + 1])[0]
        spread = padded[1:-1]
        ok = spread <= band
        if not ok.any():
            break
        # Take each mergeable pair that fits better than both its neighbouring pairs.
        take = np.flatnonzero(ok & (spread < padded[:-2]) & (spread <= padded[2:]))
        last[take] = last[take + 1]
        keep = np.ones(len(first), dtype=bool)
        keep[take + 1] = False
        first, last = first[keep], last[keep]
    return first, last
