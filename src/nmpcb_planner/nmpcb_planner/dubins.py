"""Dubins curves: the shortest path of bounded curvature between two poses, timed at a speed.

The path is Dubins' (Dubins 1957, Shkel & Lumelsky 2001); its time parametrisation is at a
reference speed.

Pure numpy. A path is three segments, each a left turn (L), a straight (S) or a right turn (R),
of one of the six words LSL, RSR, LSR, RSL, RLR, LRL. Poses are [x, y, theta].
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

WORDS = ('LSL', 'RSR', 'LSR', 'RSL', 'RLR', 'LRL')
_TWO_PI = 2.0 * np.pi


def _mod2pi(angle: float) -> float:
    return float(angle - _TWO_PI * np.floor(angle / _TWO_PI))


def _word_lengths(word: str, alpha: float, beta: float, d: float) -> Optional[Tuple[float, float, float]]:
    """Normalised segment lengths (t, p, q) of one word; None where the word does not exist.

    The frame is the one where the start lies at the origin, the goal at (d, 0) and the turning
    radius is 1.
    """
    sa, sb, ca, cb = np.sin(alpha), np.sin(beta), np.cos(alpha), np.cos(beta)
    c_ab = np.cos(alpha - beta)
    if word == 'LSL':
        p2 = 2 + d * d - 2 * c_ab + 2 * d * (sa - sb)
        if p2 < 0:
            return None
        tmp = np.arctan2(cb - ca, d + sa - sb)
        return _mod2pi(-alpha + tmp), np.sqrt(p2), _mod2pi(beta - tmp)
    if word == 'RSR':
        p2 = 2 + d * d - 2 * c_ab + 2 * d * (sb - sa)
        if p2 < 0:
            return None
        tmp = np.arctan2(ca - cb, d - sa + sb)
        return _mod2pi(alpha - tmp), np.sqrt(p2), _mod2pi(-beta + tmp)
    if word == 'LSR':
        p2 = -2 + d * d + 2 * c_ab + 2 * d * (sa + sb)
        if p2 < 0:
            return None
        p = np.sqrt(p2)
        tmp = np.arctan2(-ca - cb, d + sa + sb) - np.arctan2(-2.0, p)
        return _mod2pi(-alpha + tmp), p, _mod2pi(-_mod2pi(beta) + tmp)
    if word == 'RSL':
        p2 = -2 + d * d + 2 * c_ab - 2 * d * (sa + sb)
        if p2 < 0:
            return None
        p = np.sqrt(p2)
        tmp = np.arctan2(ca + cb, d - sa - sb) - np.arctan2(2.0, p)
        return _mod2pi(alpha - tmp), p, _mod2pi(beta - tmp)
    if word == 'RLR':
        tmp = (6 - d * d + 2 * c_ab + 2 * d * (sa - sb)) / 8
        if abs(tmp) > 1:
            return None
        p = _mod2pi(_TWO_PI - np.arccos(tmp))
        t = _mod2pi(alpha - np.arctan2(ca - cb, d - sa + sb) + p / 2)
        return t, p, _mod2pi(alpha - beta - t + p)
    if word == 'LRL':
        tmp = (6 - d * d + 2 * c_ab + 2 * d * (sb - sa)) / 8
        if abs(tmp) > 1:
            return None
        p = _mod2pi(_TWO_PI - np.arccos(tmp))
        t = _mod2pi(-alpha - np.arctan2(ca - cb, d + sa - sb) + p / 2)
        return t, p, _mod2pi(_mod2pi(beta) - alpha - t + p)
    raise ValueError(f'unknown Dubins word {word!r}')


@dataclass(frozen=True)
class DubinsPath:
    start: np.ndarray        # [x, y, theta]
    radius: float
    word: str                # e.g. 'LSR'
    segments: Tuple[float, float, float]   # segment lengths in metres

    @property
    def length(self) -> float:
        return float(sum(self.segments))

    @property
    def turning_back(self) -> float:
        """The angle (rad) the path turns beyond its net heading change: 0 for one turn, 2 pi for a loop."""
        turns = [(1.0 if letter == 'L' else -1.0) * length / self.radius
                 for letter, length in zip(self.word, self.segments) if letter != 'S']
        net = float(np.arctan2(np.sin(sum(turns)), np.cos(sum(turns))))
        return float(sum(abs(a) for a in turns) - abs(net))

    def sample(self, step: float) -> Tuple[np.ndarray, np.ndarray]:
        """Poses (M, 3) every `step` metres of arc length, and their arc lengths s (M,).

        The end pose is included exactly.
        """
        if not step > 0:
            raise ValueError(f'sampling step must be positive, got {step}')
        total = self.length
        s = np.arange(0.0, total, step)
        if len(s) == 0 or total - s[-1] > 1e-9:
            s = np.append(s, total)
        return self.poses_at(s), s

    def poses_at(self, s: np.ndarray) -> np.ndarray:
        """Poses at arc lengths s (clipped to [0, length]), evaluated in closed form per segment."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        poses = np.empty((len(s), 3))
        pose = np.asarray(self.start, dtype=float)
        begin = 0.0
        for i, (kind, seg) in enumerate(zip(self.word, self.segments)):
            end = begin + seg
            last = i == 2
            mask = (s >= begin) & ((s <= end) if last else (s < end))
            poses[mask] = _advance(pose, kind, s[mask] - begin, self.radius)
            pose = _advance(pose, kind, np.array([seg]), self.radius)[0]
            begin = end
        return poses


def _advance(pose: np.ndarray, kind: str, ds: np.ndarray, radius: float) -> np.ndarray:
    """Poses reached from `pose` after arc lengths ds along one segment."""
    x, y, th = pose
    if kind == 'S':
        return np.column_stack([x + ds * np.cos(th), y + ds * np.sin(th), th + 0 * ds])
    turn = 1.0 if kind == 'L' else -1.0
    phi = th + turn * ds / radius
    return np.column_stack([x + turn * radius * (np.sin(phi) - np.sin(th)),
                            y - turn * radius * (np.cos(phi) - np.cos(th)),
                            phi])


def candidate_paths(start, goal, radius: float) -> list:
    """All Dubins words that exist between two poses, as DubinsPath objects."""
    if not radius > 0:
        raise ValueError(f'turning radius must be positive, got {radius}')
    start = np.asarray(start, dtype=float).reshape(3)
    goal = np.asarray(goal, dtype=float).reshape(3)
    dx, dy = goal[:2] - start[:2]
    d = np.hypot(dx, dy) / radius
    # Coincident positions: measure the headings from the start heading, so that equal poses
    # give the empty path rather than a full circle.
    phi = np.arctan2(dy, dx) if d > 1e-12 else start[2]
    alpha, beta = _mod2pi(start[2] - phi), _mod2pi(goal[2] - phi)
    paths = []
    for word in WORDS:
        lengths = _word_lengths(word, alpha, beta, d)
        if lengths is not None:
            paths.append(DubinsPath(start, radius, word, tuple(float(v) * radius for v in lengths)))
    return paths


def shortest_path(start, goal, radius: float) -> DubinsPath:
    """Return the shortest of the six words between `start` and `goal` for turning radius `radius`."""
    return min(candidate_paths(start, goal, radius), key=lambda p: p.length)


def _turning_circles(start: np.ndarray, radius: float):
    """(turn: +1 left / -1 right, its one-turn word, the circle's centre) of the car's two turning circles."""
    x, y, theta = start
    for turn, word in ((1.0, 'LSL'), (-1.0, 'RSR')):
        yield turn, word, np.array([x - turn * radius * np.sin(theta), y + turn * radius * np.cos(theta)])


def turn_and_straight(start, point, radius: float) -> DubinsPath:
    """Return the shorter of the two paths of one turn and one straight from `start` to `point`.

    `point` is a position (any final heading). The path is the shortest one there when the point
    lies outside both turning circles (else a shorter one turns twice; the turning circles touch
    only at the car, so one side always has a way).
    """
    start = np.asarray(start, dtype=float).reshape(3)
    theta = start[2]
    best = None
    for turn, word, centre in _turning_circles(start, radius):
        offset = np.asarray(point, dtype=float)[:2] - centre
        d = float(np.hypot(*offset))
        if d < radius:
            continue
        # The tangent from the circle through the point leaves it at this heading.
        heading = np.arctan2(offset[1], offset[0]) - turn * (np.arccos(radius / d) - np.pi / 2)
        arc = _mod2pi(turn * (heading - theta)) * radius
        path = DubinsPath(start, radius, word, (arc, float(np.sqrt(d * d - radius * radius)), 0.0))
        if best is None or path.length < best.length:
            best = path
    return best


def turn_nearest(start, point, radius: float) -> Tuple[DubinsPath, float]:
    """Return the one-turn path to the point of a turning circle nearest `point`, and how far from `point` it ends.

    Of the two circles, the one that ends nearer. For a point inside a turning circle, which no
    turn and straight reaches (`turn_and_straight`): the car can pass near it without a loop.
    """
    start = np.asarray(start, dtype=float).reshape(3)
    theta = start[2]
    best, best_miss = None, np.inf
    for turn, word, centre in _turning_circles(start, radius):
        offset = np.asarray(point, dtype=float)[:2] - centre
        miss = abs(float(np.hypot(*offset)) - radius)
        # The car sits on the circle at the bearing theta - turn * pi / 2 from its centre.
        arc = _mod2pi(turn * (np.arctan2(offset[1], offset[0]) - theta) + np.pi / 2) * radius
        if miss < best_miss:
            best, best_miss = DubinsPath(start, radius, word, (arc, 0.0, 0.0)), miss
    return best, best_miss


def dubins_poses(start, goal, radius: float, step: float) -> Tuple[np.ndarray, np.ndarray]:
    """Poses (M, 3) and arc lengths (M,) of the shortest Dubins path, every `step` metres."""
    return shortest_path(start, goal, radius).sample(step)
