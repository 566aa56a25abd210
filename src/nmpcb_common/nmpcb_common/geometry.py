"""Planar geometry shared by every nmpcb package: convex polygons, circles, distances.

Pure numpy; no ROS. Obstacles are convex polygons (vertices counter-clockwise, halfspaces
A y <= b with unit-norm rows) or circles. Distances are Euclidean and signed: negative inside.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import List, Optional, Sequence, Union

import numpy as np

_EPS = 1e-12
# The corners of the square [-1, 1]^2, counter-clockwise.
UNIT_SQUARE = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (Andrew's monotone chain), collinear points removed."""
    pts = np.unique(np.asarray(points, dtype=float).reshape(-1, 2), axis=0)
    if len(pts) <= 2:
        return pts

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= _EPS:
            lower.pop()
        lower.append(p)
    upper: list = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= _EPS:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def _edges_and_turns(v: np.ndarray):
    """Edges v[i] -> v[i+1] (cyclic), their lengths, and the turn (cross product) at each next vertex."""
    edges = np.concatenate((v[1:], v[:1])) - v
    ex, ey = edges[:, 0], edges[:, 1]
    turn = ex * np.concatenate((ey[1:], ey[:1])) - ey * np.concatenate((ex[1:], ex[:1]))
    return edges, np.hypot(ex, ey), turn


@dataclass(frozen=True)
class ConvexPolygon:
    """A convex polygon given by its vertices in counter-clockwise order."""

    vertices: np.ndarray
    A: np.ndarray = field(init=False, repr=False, compare=False)
    b: np.ndarray = field(init=False, repr=False, compare=False)
    edges: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        # Every consumer of an obstacle set builds tens of these per scan: few numpy calls
        # (np.roll and einsum cost several times the arithmetic on such small arrays).
        v = np.asarray(self.vertices, dtype=float).reshape(-1, 2)
        if len(v) < 3:
            raise ValueError(f'a polygon needs at least 3 vertices, got {len(v)}')
        if not np.isfinite(v).all():
            raise ValueError('polygon vertices must be finite')
        edges, lengths, turn = _edges_and_turns(v)
        if lengths.min() < 1e-9:
            raise ValueError('polygon has a zero-length edge')
        if turn.max() <= 0:
            v = v[::-1]
            edges, lengths, turn = _edges_and_turns(v)
        if turn.min() <= -1e-9 * lengths.max() ** 2 or turn.max() <= 0:
            raise ValueError('polygon vertices are not convex and counter-clockwise')
        self._set(v, edges, lengths)

    def _set(self, v: np.ndarray, edges: np.ndarray, lengths: np.ndarray) -> None:
        normals = np.column_stack((edges[:, 1], -edges[:, 0])) / lengths[:, None]
        self._assign(v, edges, normals, (normals * v).sum(axis=1))

    def _assign(self, v: np.ndarray, edges: np.ndarray, A: np.ndarray, b: np.ndarray) -> None:
        object.__setattr__(self, 'vertices', v)
        object.__setattr__(self, 'edges', edges)
        object.__setattr__(self, 'A', A)
        object.__setattr__(self, 'b', b)

    @classmethod
    def _of_checked(cls, v: np.ndarray, edges: np.ndarray, A: np.ndarray, b: np.ndarray) -> 'ConvexPolygon':
        """Return the polygon whose checks and halfspaces its caller already made (see convex_polygons)."""
        polygon = object.__new__(cls)
        polygon._assign(v, edges, A, b)
        return polygon

    @classmethod
    def from_points(cls, points: np.ndarray) -> 'ConvexPolygon':
        return cls(convex_hull(points))

    @classmethod
    def rectangle(cls, cx: float, cy: float, length: float, width: float,
                  yaw: float = 0.0) -> 'ConvexPolygon':
        if not (length > 0 and width > 0):
            raise ValueError('a rectangle needs a positive length and width')
        half = UNIT_SQUARE * [length / 2, width / 2]
        c, s = np.cos(yaw), np.sin(yaw)
        rotation = np.array([[c, s], [-s, c]])
        # Convex and counter-clockwise by construction: skip the general checks, since the
        # simulator builds the car's footprint at every physics step.
        rect = object.__new__(cls)
        vertices = half @ rotation + [cx, cy]
        rect._set(vertices, np.roll(vertices, -1, axis=0) - vertices,
                  np.array([length, width, length, width], dtype=float))
        return rect

    @cached_property
    def centroid(self) -> np.ndarray:
        return self.vertices.mean(axis=0)

    @cached_property
    def bounding_radius(self) -> float:
        """Radius of the smallest centroid-centred circle containing the polygon."""
        return float(np.max(np.hypot(*(self.vertices - self.centroid).T)))

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Exact signed Euclidean distance of each point (m, 2) to the polygon."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        a, ab = self.vertices, self.edges
        ap = p[:, None, :] - a[None, :, :]
        t = np.clip(np.einsum('mnk,nk->mn', ap, ab) / np.einsum('nk,nk->n', ab, ab), 0.0, 1.0)
        gap = p[:, None, :] - (a[None] + t[..., None] * ab[None])
        d_edge = np.sqrt(np.min(np.einsum('mnk,mnk->mn', gap, gap), axis=1))
        inside = np.all(p @ self.A.T - self.b <= 0.0, axis=1)
        return np.where(inside, -d_edge, d_edge)

    def closest_points(self, points: np.ndarray) -> np.ndarray:
        """Closest point of the polygon (boundary or interior) to each point (m, 2)."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        a, ab = self.vertices, self.edges
        ap = p[:, None, :] - a[None, :, :]
        t = np.clip(np.einsum('mnk,nk->mn', ap, ab) / np.einsum('nk,nk->n', ab, ab), 0.0, 1.0)
        closest = a[None] + t[..., None] * ab[None]
        best = np.argmin(np.linalg.norm(p[:, None, :] - closest, axis=2), axis=1)
        result = closest[np.arange(len(p)), best]
        inside = np.all(p @ self.A.T - self.b <= 0.0, axis=1)
        result[inside] = p[inside]
        return result

    def as_polygon(self, sides: int = 0) -> 'ConvexPolygon':
        return self

    def clipped(self, A: np.ndarray, b: np.ndarray) -> Optional['ConvexPolygon']:
        """Return the part of the polygon inside every halfspace A y <= b; None if too little is left.

        Rows of A are unit normals, or zero: a zero row bounds nothing (a padded row).
        """
        v = self.vertices
        for normal, offset in zip(np.asarray(A, dtype=float), np.asarray(b, dtype=float)):
            if not normal.any():
                continue
            outside = v @ normal - offset
            if (outside <= 0).all():
                continue
            if (outside > 0).all():
                return None
            following, beyond = np.roll(v, -1, axis=0), np.roll(outside, -1)
            kept = []
            for vertex, next_vertex, here, there in zip(v, following, outside, beyond):
                if here <= 0:
                    kept.append(vertex)
                if (here > 0) != (there > 0):
                    kept.append(vertex + here / (here - there) * (next_vertex - vertex))
            v = np.array(kept)
        try:
            return ConvexPolygon.from_points(v)
        except ValueError:
            return None

    def translated(self, offset: np.ndarray) -> 'ConvexPolygon':
        """Return the polygon moved by `offset` (2,); its checks and halfspaces carry over."""
        offset = np.asarray(offset, dtype=float)
        return ConvexPolygon._of_checked(self.vertices + offset, self.edges, self.A, self.b + self.A @ offset)


def convex_polygons(flat: np.ndarray, sizes: np.ndarray) -> List[Optional[ConvexPolygon]]:
    """Return the ConvexPolygon of each run of vertices, or None where ConvexPolygon would refuse it.

    Polygon k is flat[start_k:start_k + sizes[k]], start_k the sum of the sizes before it. The
    checks of the constructor run for all of them at once: an obstacle set brings tens of
    polygons per scan to each of its readers, and per polygon the checks cost several times
    what the arithmetic does. Runs that are not already counter-clockwise go through the
    constructor itself.
    """
    flat = np.asarray(flat, dtype=float).reshape(-1, 2)
    sizes = np.asarray(sizes, dtype=int)
    starts = np.cumsum(sizes) - sizes
    out: List[Optional[ConvexPolygon]] = [None] * len(sizes)
    big = np.flatnonzero(sizes >= 3)
    if not len(big):
        return out
    owner = np.repeat(np.arange(len(big)), sizes[big])
    first = (np.cumsum(sizes[big]) - sizes[big])
    rows = starts[big][owner] + np.arange(len(owner)) - first[owner]
    v = flat[rows]
    following = np.arange(1, len(v) + 1)
    following[first + sizes[big] - 1] = first
    edges = v[following] - v
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    turn = edges[:, 0] * edges[following, 1] - edges[:, 1] * edges[following, 0]
    with np.errstate(invalid='ignore'):
        finite = np.logical_and.reduceat(np.isfinite(v).all(axis=1), first)
        longest = np.maximum.reduceat(lengths, first)
        counter_clockwise = finite & (np.minimum.reduceat(lengths, first) >= 1e-9) \
            & (np.minimum.reduceat(turn, first) > -1e-9 * longest ** 2) & (np.maximum.reduceat(turn, first) > 0)
    normals = np.column_stack((edges[:, 1], -edges[:, 0])) / np.where(lengths > 0, lengths, 1.0)[:, None]
    offsets = (normals * v).sum(axis=1)
    for j, k in enumerate(big.tolist()):
        a, z = first[j], first[j] + sizes[k]
        if counter_clockwise[j]:
            out[k] = ConvexPolygon._of_checked(v[a:z], edges[a:z], normals[a:z], offsets[a:z])
        elif finite[j]:
            try:
                out[k] = ConvexPolygon(v[a:z])
            except ValueError:
                pass
    return out


@dataclass(frozen=True)
class Circle:
    center: np.ndarray
    radius: float

    def __post_init__(self):
        c = np.asarray(self.center, dtype=float).reshape(2)
        if not np.all(np.isfinite(c)) or not np.isfinite(self.radius) or self.radius <= 0:
            raise ValueError('a circle needs a finite centre and a positive radius')
        object.__setattr__(self, 'center', c)
        object.__setattr__(self, 'radius', float(self.radius))

    @property
    def centroid(self) -> np.ndarray:
        return self.center

    @property
    def bounding_radius(self) -> float:
        return self.radius

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(np.asarray(points, dtype=float))
        return np.hypot(*(p - self.center).T) - self.radius

    def as_polygon(self, sides: int = 12) -> ConvexPolygon:
        """Circumscribed regular polygon, so the polygon always covers the circle."""
        angles = np.arange(sides) * 2 * np.pi / sides
        r = self.radius / np.cos(np.pi / sides)
        return ConvexPolygon(self.center + r * np.column_stack([np.cos(angles), np.sin(angles)]))

    def translated(self, offset: np.ndarray) -> 'Circle':
        """Return the circle moved by `offset` (2,)."""
        return Circle(self.center + offset, self.radius)


Obstacle = Union[ConvexPolygon, Circle]


def polygons_intersect(p: ConvexPolygon, q: ConvexPolygon) -> bool:
    """Separating-axis test on the edge normals of both polygons (touching counts)."""
    for poly_a, poly_b in ((p, q), (q, p)):
        proj = poly_b.vertices @ poly_a.A.T - poly_a.b
        if np.any(np.all(proj > 0.0, axis=0)):
            return False
    return True


def polygon_distance(p: ConvexPolygon, obstacle: Obstacle) -> float:
    """Euclidean distance between a convex polygon and an obstacle; 0 when they touch or overlap."""
    if isinstance(obstacle, Circle):
        return max(0.0, float(p.signed_distance(obstacle.center)[0]) - obstacle.radius)
    if polygons_intersect(p, obstacle):
        return 0.0
    d_pq = np.min(np.abs(obstacle.signed_distance(p.vertices)))
    d_qp = np.min(np.abs(p.signed_distance(obstacle.vertices)))
    return float(min(d_pq, d_qp))


def segment_distance(start: np.ndarray, end: np.ndarray, polygon: ConvexPolygon) -> float:
    """Euclidean distance between the segment from `start` to `end` and a convex polygon; 0 when they meet."""
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    direction = end - start
    # The segment's part inside every halfspace (Liang-Barsky): a.(start + t direction) <= b.
    room, rate = polygon.b - polygon.A @ start, polygon.A @ direction
    parallel = np.abs(rate) < _EPS
    if not np.any(parallel & (room < 0)):
        with np.errstate(divide='ignore'):
            bound = room / np.where(parallel, 1.0, rate)
        entry = max(0.0, bound[~parallel & (rate < 0)].max(initial=-np.inf))
        leave = min(1.0, bound[~parallel & (rate > 0)].min(initial=np.inf))
        if entry <= leave:
            return 0.0
    # Apart, the nearest pair holds an end of the segment or a vertex of the polygon.
    ends = float(polygon.signed_distance(np.stack([start, end])).min())
    length2 = float(direction @ direction)
    t = np.clip((polygon.vertices - start) @ direction / length2, 0.0, 1.0) if length2 > 0 else 0.0
    nearest = start + np.multiply.outer(t, direction) if length2 > 0 else start
    return min(ends, float(np.hypot(*(polygon.vertices - nearest).T).min()))


def clearance(footprint: ConvexPolygon, obstacles: Sequence[Obstacle]) -> float:
    """Smallest distance from the footprint to any obstacle (inf when there are none)."""
    return min((polygon_distance(footprint, o) for o in obstacles), default=float('inf'))


def wrap_angle(angle):
    """Wrap to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi
