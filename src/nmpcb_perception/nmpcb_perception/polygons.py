"""Convex polygons for straight pieces of returns, built so that no ray of the scan crosses them.

A piece's polygon is the band of width `thickness` just behind its rearmost return (seen from
the sensor), along its least-squares line, clipped to the cone of bearings of its own returns
widened by half a beam spacing each side. Why this shape:

- every ray of the piece ends at a return in front of (or on) the band, so it never enters the
  polygon, even when the surface is seen edge-on and the noisy returns zig-zag along it;
- the cone clip keeps the polygon out of the neighbouring beams, which saw something else;
- each return lies within the piece's spread across its line (at most `range_noise`) of the
  polygon's front face, and the polygon is as thin as the sensor noise: it is never inflated
  by a clearance margin (that is the controller's business).

Polygons are stacked halfplanes (K, 6, 3), rows (a_x, a_y, b) meaning a . y <= b: front, back,
the two ends, the two cone sides; all in the laser frame (sensor at the origin), vectorised
over pieces.
"""
from __future__ import annotations

from functools import cached_property
from typing import Tuple

import numpy as np

HALFPLANES = 6
_TURN_CLOCKWISE = np.array([1.0, -1.0])   # (x, y) reversed and times this: turned by -90 degrees
_NO_CONSTRAINT = np.array([0.0, 0.0, 1.0])
_DUPLICATE = 1e-7   # m; vertices closer than this are one
# Two clips of a rectangle, each doubling the slots: room for every vertex a clip can make.
SLOTS = 16
_SLOT_INDEX = np.arange(SLOTS)


class Ragged:
    """The vertices of many polygons in one array.

    Polygon k is flat[start[k]:start[k] + size[k]] (size 0: no polygon).
    """

    def __init__(self, flat: np.ndarray, size: np.ndarray):
        self.flat = flat
        self.size = size

    @cached_property
    def start(self) -> np.ndarray:
        return np.cumsum(self.size) - self.size

    def __len__(self) -> int:
        return len(self.size)

    def polygon(self, k: int) -> np.ndarray:
        a = self.start[k]
        return self.flat[a:a + self.size[k]]


class Polygons:
    """The vertices of many polygons, each in a row of SLOTS slots.

    Polygon k is corners[k, :size[k]]; the slots after them repeat its last vertex, so that a
    reduction over all slots sees its vertices only (size 0: no polygon, its slots hold anything).
    Taking, joining and moving them is one array operation each.
    """

    def __init__(self, corners: np.ndarray, size: np.ndarray):
        self.corners = corners
        self.size = size

    def __len__(self) -> int:
        return len(self.size)

    @staticmethod
    def empty() -> 'Polygons':
        return Polygons(np.zeros((0, SLOTS, 2)), np.zeros(0, dtype=int))

    def take(self, index: np.ndarray) -> 'Polygons':
        return Polygons(self.corners[index], self.size[index])

    def concat(self, *others: 'Polygons') -> 'Polygons':
        return Polygons(np.concatenate([self.corners, *(o.corners for o in others)]),
                        np.concatenate([self.size, *(o.size for o in others)]))

    def mapped(self, rotation: np.ndarray, shift: np.ndarray) -> 'Polygons':
        """Return the polygons moved by y -> rotation y + shift."""
        # As one (n, 2) product: the same arithmetic, to the bit, as moving the vertices alone.
        moved = self.corners.reshape(-1, 2) @ rotation.T + shift
        return Polygons(moved.reshape(self.corners.shape), self.size)

    def ragged(self) -> Ragged:
        return Ragged(self.corners[_SLOT_INDEX < self.size[:, None]], self.size)


def band_polygons(mean: np.ndarray, normal: np.ndarray, face: np.ndarray, u_lo: np.ndarray,
                  u_hi: np.ndarray, cone_lo: np.ndarray, cone_hi: np.ndarray, thickness: float,
                  end_margin: float) -> Tuple[np.ndarray, Polygons]:
    """Halfplanes and counter-clockwise vertices of each piece's polygon.

    mean, normal: the piece's line, normal pointing away from the sensor; face: offset of its
    rearmost return along the normal; u_lo, u_hi: its extent along the line (widened by
    end_margin); cone_lo, cone_hi: the bearings it may not leave. A piece whose cone would
    leave nothing of the band (a degenerate fit) keeps the bare band.
    """
    along = normal[:, ::-1] * _TURN_CLOCKWISE
    n_c = (normal * mean).sum(axis=1)
    u_c = (along * mean).sum(axis=1)
    h = np.empty((len(mean), HALFPLANES, 3))
    h[:, 0, :2], h[:, 0, 2] = -normal, -(n_c + face)
    h[:, 1, :2], h[:, 1, 2] = normal, n_c + face + thickness
    h[:, 2, :2], h[:, 2, 2] = -along, -(u_c + u_lo - end_margin)
    h[:, 3, :2], h[:, 3, 2] = along, u_c + u_hi + end_margin
    # Keep bearings >= cone_lo: cross(d_lo, y) >= 0, and <= cone_hi: cross(d_hi, y) <= 0.
    h[:, 4, 0], h[:, 4, 1], h[:, 4, 2] = np.sin(cone_lo), -np.cos(cone_lo), 0.0
    h[:, 5, 0], h[:, 5, 1], h[:, 5, 2] = -np.sin(cone_hi), np.cos(cone_hi), 0.0
    # A cone as wide as pi is no cone (a surface passing round the sensor): the ends bound it.
    h[cone_hi - cone_lo >= np.pi - 1e-6, 4:] = _NO_CONSTRAINT

    u_start, u_end, s_back = u_lo - end_margin, u_hi + end_margin, face + thickness
    u = np.array([u_start, u_end, u_end, u_start]).T
    s = np.array([face, face, s_back, s_back]).T
    # (along, normal) is right-handed, so this order is counter-clockwise. The clipping works on
    # vertices as (x or y, polygon, slot): numpy is slow over a trailing axis of 2.
    rectangle = mean.T[..., None] + u * along.T[..., None] + s * normal.T[..., None]
    poly, left = _clip(rectangle, h[:, 4])
    poly, still_left = _clip(poly, h[:, 5])
    keep = _distinct(poly, left & still_left)
    size = keep.sum(axis=1)
    empty = size < 3
    if empty.any():
        h[empty, 4:] = _NO_CONSTRAINT
        poly[:, empty] = np.repeat(rectangle[:, empty], SLOTS // 4, axis=2)
        keep = _distinct(poly, np.ones(len(keep), dtype=bool))
        size = keep.sum(axis=1)
    # The kept slots first, in order, then the last of them repeated.
    offsets = _row_offsets(len(keep), SLOTS)
    order = np.argsort(~keep, axis=1, kind='stable').reshape(-1)
    slot = order[np.minimum(_SLOT_INDEX, size[:, None] - 1) + offsets] + offsets
    return h, Polygons(poly.reshape(2, -1)[:, slot].transpose(1, 2, 0).copy(), size)


def _row_offsets(rows: int, width: int) -> np.ndarray:
    """Index of each row's first element in a flattened (rows, width) array, as a column."""
    return (np.arange(rows) * width)[:, None]


def _clip(poly: np.ndarray, halfplane: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Sutherland-Hodgman: clip convex polygons (2, K, N: x or y, polygon, slot), padded by repeating vertices.

    The halfplanes (K, 3) are a . y <= b. Returns the clipped polygons (2, K, 2N), padded the
    same way, and whether any part of each was left.
    """
    _, k, n = poly.shape
    side = poly[0] * halfplane[:, 0, None] + poly[1] * halfplane[:, 1, None] - halfplane[:, 2, None]
    inside = side <= 0
    nxt = _NEXT[n]
    crossing = inside != inside[:, nxt]
    with np.errstate(divide='ignore', invalid='ignore'):
        t = np.where(crossing, side / (side - side[:, nxt]), 0.0)
    # Each edge gives its start (if inside), then its crossing (if any).
    out = np.empty((2, k, n, 2))
    out[..., 0] = poly
    out[..., 1] = poly + t * (poly[..., nxt] - poly)
    kept = np.empty((k, n, 2), dtype=bool)
    kept[..., 0] = inside
    kept[..., 1] = crossing
    kept = kept.reshape(k, 2 * n)
    # Fill each dropped slot with the last kept vertex before it, cyclically, keeping the order.
    source = np.maximum.accumulate(np.where(kept, _SLOT_INDEX[:2 * n], -1), axis=1)
    final_kept = 2 * n - 1 - np.argmax(kept[:, ::-1], axis=1)
    source = np.where(source < 0, final_kept[:, None], source) + _row_offsets(k, 2 * n)
    return out.reshape(2, -1)[:, source], kept.any(axis=1)


# Index of the vertex after each vertex of an n-gon (np.roll is slower for these small arrays).
_NEXT = {n: (np.arange(n) + 1) % n for n in (4, 8, 16)}


def _distinct(poly: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """Which slots of padded polygons (2, K, N) hold distinct vertices (none for polygons not alive)."""
    step = poly - poly[..., _PREVIOUS]
    return (np.hypot(step[0], step[1]) > _DUPLICATE) & alive[:, None]


_PREVIOUS = (np.arange(SLOTS) - 1) % SLOTS


def ray_entry(h: np.ndarray, directions: np.ndarray, shrink: float = 0.0) -> np.ndarray:
    """Distance from the origin along each unit direction (M, 2) at which it enters polygon h.

    h is (M, 6, 3), shrunk by `shrink` (inf where it misses; 0 where the origin is inside).
    """
    a_d = h[..., 0] * directions[:, None, 0] + h[..., 1] * directions[:, None, 1]
    b = h[..., 2] - shrink
    with np.errstate(divide='ignore', invalid='ignore'):
        bound = b / a_d
    enter = np.max(np.where(a_d < 0, bound, 0.0), axis=1)
    leave = np.min(np.where(a_d > 0, bound, np.inf), axis=1)
    parallel_outside = np.any((a_d == 0) & (b < 0), axis=1)
    return np.where((enter < leave) & ~parallel_outside, enter, np.inf)
