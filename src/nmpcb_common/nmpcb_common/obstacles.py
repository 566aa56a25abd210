"""Obstacle sets as planners and controllers use them, every obstacle a convex polygon.

Circles are circumscribed, and the polygons packed so that distances and contact tests of
many points and rectangles take a handful of numpy calls, rebuilt only when the set changes.

Pure numpy; no ROS.
"""
from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np

from nmpcb_common.geometry import UNIT_SQUARE, Circle, ConvexPolygon


class PackedPolygons:
    """Convex polygons packed edge by edge, for vectorised distances and contact tests.

    The polygons are padded to one vertex count, the last vertex and facet repeated, so that
    the signed distances of many points to all of them, and the contact tests of many
    rectangles, take a handful of numpy calls (these run every control step).
    """

    def __init__(self, polygons: Sequence[ConvexPolygon]):
        self.polygons = list(polygons)
        counts = np.array([len(p.vertices) for p in self.polygons], dtype=int)
        self._starts = np.cumsum(counts) - counts
        if self.polygons:
            # A handful of concatenations, whatever the number of polygons: a new set comes with every scan.
            self._a = np.concatenate([p.vertices for p in self.polygons])
            self._ab = np.concatenate([p.edges for p in self.polygons])
            self._A = np.concatenate([p.A for p in self.polygons])
            self._b = np.concatenate([p.b for p in self.polygons])
            self._ab2 = np.einsum('nk,nk->n', self._ab, self._ab)
            padded = self._starts[:, None] + np.minimum(np.arange(counts.max()), counts[:, None] - 1)
            self._pv, self._pA, self._pb = self._a[padded], self._A[padded], self._b[padded]   # (P, F, ...)

    def __len__(self) -> int:
        return len(self.polygons)

    def padded_vertices(self, subset: np.ndarray) -> np.ndarray:
        """Return the vertices (len(subset), F, 2) of the polygons in `subset`, each padded by repeating its last."""
        return self._pv[subset]

    def gaps(self, corners: np.ndarray, subset: np.ndarray) -> np.ndarray:
        """Return (len(subset), T) the widest gap between each rectangle (T, 4, 2) and each polygon.

        Separating-axis test on the polygon's normals and the rectangle's two axes: a gap along
        an axis is at most the true distance, so a gap above a margin proves the margin kept
        (<= 0: they may touch).
        """
        A, b, V = self._pA[subset], self._pb[subset], self._pv[subset]
        P, F, T = len(A), A.shape[1], len(corners)
        # Plain matrix products (einsum is slow at these sizes).
        facet = (corners.reshape(-1, 2) @ A.reshape(-1, 2).T).reshape(T, 4, P, F) - b
        gap = facet.min(axis=1).max(axis=2).T                                        # (P, T)
        edges = corners[:, [1, 2]] - corners[:, [0, 1]]                              # (T, 2, 2)
        axes = edges / np.linalg.norm(edges, axis=2, keepdims=True)
        lo = np.einsum('tak,tak->ta', corners[:, [0, 1]], axes)
        hi = np.einsum('tak,tak->ta', corners[:, [1, 2]], axes)
        proj = (V.reshape(-1, 2) @ axes.reshape(-1, 2).T).reshape(P, F, T, 2)
        return np.maximum(gap, np.maximum(proj.min(axis=1) - hi, lo - proj.max(axis=1)).max(axis=2))

    def touches(self, corners: np.ndarray, subset: np.ndarray, margin) -> np.ndarray:
        """Return (len(subset), T) whether each rectangle (T, 4, 2) may come within `margin` of each polygon.

        `margin`: one for all rectangles, or one per rectangle (T,). `False` proves the margin
        is kept (see `gaps`).
        """
        margin = np.broadcast_to(np.asarray(margin, dtype=float), (len(corners),))
        return ~(self.gaps(corners, subset) > margin)

    def signed_distance(self, points: np.ndarray, subset: Optional[np.ndarray] = None) -> np.ndarray:
        """(len(polygons) or len(subset), M) exact signed distances of points (M, 2)."""
        pts = np.atleast_2d(points)
        if not self.polygons:
            return np.zeros((0, len(pts)))
        ap = pts[None, :, :] - self._a[:, None, :]                              # (E, M, 2)
        t = np.clip(np.einsum('emk,ek->em', ap, self._ab) / self._ab2[:, None], 0.0, 1.0)
        gap = ap - t[..., None] * self._ab[:, None, :]
        d_edge = np.minimum.reduceat(np.sqrt(np.einsum('emk,emk->em', gap, gap)), self._starts, axis=0)
        outside = np.maximum.reduceat(pts @ self._A.T - self._b[None, :], self._starts, axis=1).T > 0
        d = np.where(outside, d_edge, -d_edge)
        return d if subset is None else d[subset]


class ObstacleSet:
    """An obstacle set (ConvexPolygon / Circle with stable keys) as packed polygons.

    Circles are circumscribed by `circle_sides`-gons; the set is built again only when it
    changes (other keys, or other objects under the same keys, as each new perception message
    brings).
    """

    def __init__(self, circle_sides: int):
        self.circle_sides = circle_sides
        self.packed = PackedPolygons([])
        self._key: tuple = ()
        self._source: list = []

    def update(self, obstacles: Sequence, ids: Sequence) -> 'PackedPolygons':
        key = tuple(ids)
        if self._key != key or len(self._source) != len(obstacles) or any(
                a is not b for a, b in zip(self._source, obstacles)):
            self.packed = PackedPolygons([o.as_polygon(self.circle_sides) if isinstance(o, Circle) else o
                                          for o in obstacles])
            self._key, self._source = key, list(obstacles)
        return self.packed



def box_distance(points: np.ndarray, centre: np.ndarray, heading: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Signed distance (M,) of points (M, 2) to a rectangle: centre, unit heading, half sizes."""
    d = points - centre
    local = np.abs(np.column_stack([d @ heading, d[:, 1] * heading[0] - d[:, 0] * heading[1]])) - half
    return np.hypot(*np.maximum(local, 0.0).T) + np.minimum(local.max(axis=1), 0.0)


class RectangleClearance:
    """Least distance from a rectangle that moves to fixed obstacles (ConvexPolygon and Circle).

    The simulator asks at every physics step (200 Hz), so each question takes a handful of
    numpy calls: a lower bound from each polygon's bounding circle leaves the far ones out, and
    the rest share one vectorised pass (the distances of `geometry.polygon_distance`).
    """

    def __init__(self, obstacles: Sequence):
        polygons = [o for o in obstacles if not isinstance(o, Circle)]
        circles = [o for o in obstacles if isinstance(o, Circle)]
        self._packed = PackedPolygons(polygons)
        self._centres = np.array([p.centroid for p in polygons]).reshape(-1, 2)
        self._radii = np.array([p.bounding_radius for p in polygons])
        self._circle_centres = np.array([c.center for c in circles]).reshape(-1, 2)
        self._circle_radii = np.array([c.radius for c in circles])

    def __call__(self, centre, yaw: float, length: float, width: float, within: float = np.inf) -> float:
        """Distance from the rectangle to the nearest obstacle, 0 when they touch or overlap.

        Polygons whose bounding circle lies farther than `within` are left out: a result up to
        `within` is exact, a larger one only says that nothing is within `within`.
        """
        centre = np.asarray(centre, dtype=float)
        heading = np.array([np.cos(yaw), np.sin(yaw)])
        half = np.array([length / 2, width / 2])
        nearest = np.inf
        if len(self._circle_radii):
            nearest = max(0.0, float((box_distance(self._circle_centres, centre, heading, half)
                                      - self._circle_radii).min()))
        if not len(self._radii):
            return nearest
        lower = box_distance(self._centres, centre, heading, half) - self._radii
        near = np.flatnonzero(lower <= within)
        if not len(near):
            return nearest
        left = np.array([-heading[1], heading[0]])
        corners = centre + UNIT_SQUARE * half @ np.stack([heading, left])
        # Only a polygon whose bounding circle reaches the rectangle can overlap it.
        reaching = near[lower[near] <= 0.0]
        if len(reaching) and self._packed.touches(corners[None], reaching, 0.0).any():
            return 0.0
        to_corners = np.abs(self._packed.signed_distance(corners, near)).min(axis=1)
        vertices = self._packed.padded_vertices(near)
        to_vertices = box_distance(vertices.reshape(-1, 2), centre, heading, half).reshape(len(near), -1).min(axis=1)
        return min(nearest, float(np.minimum(to_corners, to_vertices).min()))


class MovingRectangleClearance:
    """Least distance from a rectangle to obstacles that translate (walkers, nmpcb_common.moving).

    Each obstacle is given where it starts and asked about with its displacement: the distance
    from the rectangle to an obstacle moved by d is the distance from the rectangle moved by -d
    to the obstacle, so nothing is rebuilt as they move. The simulator asks at every physics step
    about a few walkers: the circles' distances and the polygons' lower bounds (from their
    bounding circles) are plain float arithmetic, several times faster than numpy on so few;
    only a polygon whose bound lies within `within` has a RectangleClearance asked.
    """

    def __init__(self, shapes: Sequence):
        self._centres = [tuple(s.centroid.tolist()) for s in shapes]
        self._radii = [s.bounding_radius for s in shapes]
        self._polygons = {i: RectangleClearance([s]) for i, s in enumerate(shapes) if not isinstance(s, Circle)}

    def __call__(self, centre, yaw: float, length: float, width: float, offsets: np.ndarray,
                 within: float = np.inf) -> float:
        """Distance from the rectangle to the nearest obstacle, each moved by its row of `offsets` (K, 2).

        As RectangleClearance's: a result up to `within` is exact, a larger one only says that
        nothing is within `within`.
        """
        cx, cy = float(centre[0]), float(centre[1])
        c, s = math.cos(yaw), math.sin(yaw)
        half_length, half_width = length / 2, width / 2
        lower = []
        for (x, y), radius, (dx, dy) in zip(self._centres, self._radii, np.asarray(offsets).tolist()):
            px, py = x + dx - cx, y + dy - cy
            u, w = abs(px * c + py * s) - half_length, abs(py * c - px * s) - half_width
            lower.append(math.hypot(max(u, 0.0), max(w, 0.0)) + min(max(u, w), 0.0) - radius)
        nearest = math.inf
        for i in sorted(range(len(lower)), key=lower.__getitem__):
            if lower[i] > min(nearest, within):
                break
            polygon = self._polygons.get(i)
            nearest = min(nearest, max(0.0, lower[i]) if polygon is None else
                          polygon(np.array([cx, cy]) - offsets[i], yaw, length, width, within))
        return nearest if nearest < math.inf or not lower else max(0.0, min(lower))
