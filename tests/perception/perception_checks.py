"""Checks of perception output, written independently of the implementation.

Exact point-to-edge distances and ray-polygon intersections (Cyrus-Beck), over every pair that
a bounding-circle test cannot rule out, vectorised with numpy.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

# A ray that touches a polygon's boundary, or enters it by less than this, does not cross it.
TOUCH = 1e-6  # m


class PolygonSet:
    """Many polygons (each (V, 2) vertices, meant counter-clockwise) as flat edge arrays."""

    def __init__(self, polygons: Sequence[np.ndarray]):
        polygons = [np.asarray(p, dtype=float).reshape(-1, 2) for p in polygons]
        self.count = len(polygons)
        sizes = np.array([len(p) for p in polygons], dtype=int)
        self.start = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
        self.size = sizes
        flat = np.concatenate(polygons) if polygons else np.zeros((0, 2))
        nxt = np.arange(1, len(flat) + 1)
        nxt[self.start + sizes - 1] = self.start
        self.a, self.ab = flat, flat[nxt] - flat
        self.owner = np.repeat(np.arange(self.count), sizes)
        self.length = np.hypot(*self.ab.T)
        # Turn at each edge's end vertex: positive everywhere for a strictly convex CCW polygon.
        self.turn = self.ab[:, 0] * self.ab[nxt, 1] - self.ab[:, 1] * self.ab[nxt, 0]
        starts = self.start[sizes > 0]
        self.centre = np.add.reduceat(flat, starts, axis=0) / sizes[sizes > 0, None] if len(starts) \
            else np.zeros((0, 2))
        self.radius = np.maximum.reduceat(np.hypot(*(flat - self.centre[self.owner]).T), starts) \
            if len(starts) else np.zeros(0)
        with np.errstate(divide='ignore', invalid='ignore'):
            self.normal = np.column_stack([self.ab[:, 1], -self.ab[:, 0]]) / self.length[:, None]
        self.b = (self.normal * self.a).sum(axis=1)

    def invalid(self) -> np.ndarray:
        """Return the indices of polygons that are not valid.

        Valid is finite, convex, counter-clockwise, with >= 3 vertices and no degenerate edge
        (what nmpcb_common.geometry.ConvexPolygon accepts, and then some).
        """
        if not self.count:
            return np.zeros(0, dtype=int)
        bad = self.size < 3
        ok = np.isfinite(self.a).all(axis=1) & (self.length >= 1e-9) & (self.turn >= -1e-12)
        bad |= np.bincount(self.owner, weights=~ok, minlength=self.count) > 0
        bad |= np.bincount(self.owner, weights=self.turn > 0, minlength=self.count) == 0
        return np.flatnonzero(bad)

    def boundary_distance(self, points: np.ndarray, within: float) -> np.ndarray:
        """Distance from each point to the nearest polygon boundary, where that is below `within` (inf otherwise)."""
        best = np.full(len(points), np.inf)
        if not self.count:
            return best
        gap = np.hypot(*(points[:, None, :] - self.centre[None]).transpose(2, 0, 1)) - self.radius[None]
        pt, poly = np.nonzero(gap <= within)
        pt_e, edge = self._edges_of(pt, poly)
        ap = points[pt_e] - self.a[edge]
        ab = self.ab[edge]
        t = np.clip((ap * ab).sum(1) / (ab * ab).sum(1), 0, 1)
        d = np.hypot(*(ap - t[:, None] * ab).T)
        np.minimum.at(best, pt_e, d)
        return best

    def crossed_by(self, origin: np.ndarray, directions: np.ndarray, reach: np.ndarray) -> np.ndarray:
        """Whether each ray segment passes through the interior of any polygon (deeper than TOUCH).

        The segments are origin + l * direction, 0 <= l <= reach.
        """
        crossed = np.zeros(len(directions), dtype=bool)
        if not self.count:
            return crossed
        c = self.centre - origin
        along = np.clip(directions @ c.T, 0, reach[:, None])
        gap = np.hypot(*(along[..., None] * directions[:, None, :] - c[None]).transpose(2, 0, 1))
        ray, poly = np.nonzero(gap <= self.radius[None])
        ray_e, edge = self._edges_of(ray, poly)
        nd = (self.normal[edge] * directions[ray_e]).sum(axis=1)
        b = self.b[edge] - TOUCH - self.normal[edge] @ origin
        with np.errstate(divide='ignore', invalid='ignore'):
            bound = b / nd
        starts = np.concatenate([[0], np.cumsum(self.size[poly])[:-1]]).astype(int)
        if not len(starts):
            return crossed
        enter = np.maximum.reduceat(np.where(nd < 0, bound, 0.0), starts)
        leave = np.minimum.reduceat(np.where(nd > 0, bound, np.inf), starts)
        parallel_out = np.maximum.reduceat(((nd == 0) & (b < 0)).astype(int), starts) > 0
        hit = (enter < leave) & (enter < reach[ray]) & ~parallel_out
        crossed[ray[hit]] = True
        return crossed

    def _edges_of(self, item: np.ndarray, poly: np.ndarray):
        """Each (item, polygon) pair expanded to (item, edge) pairs, edges grouped per pair."""
        reps = self.size[poly]
        offset = np.arange(reps.sum()) - np.repeat(np.cumsum(reps) - reps, reps)
        return np.repeat(item, reps), np.repeat(self.start[poly], reps) + offset
