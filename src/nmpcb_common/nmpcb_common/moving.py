"""Obstacles that move (walkers): a shape carried at a constant velocity or along a path.

A moving obstacle only translates: its shape, given where it starts, is displaced by its
`offset(t)`. Its clock `t` is the run's (the simulator's `run_time`: seconds since the first
command that told the car to move), so a walker waits for the car however long the stack takes
to start, and meets it where its scenario timed it to; before its `delay` has passed it stands
where it starts.

Two motions:

- `velocity` (vx, vy): straight on for ever, from its start once the delay has passed.
- `path` with a `speed`: the shape's reference point (a circle's centre, the mean of a
  polygon's vertices) walks from where it starts through the path's points in order, at the
  speed; at the end it `stop`s there, `loop`s (straight back to where it started, and round
  again) or walks the path in `reverse` back to its start and again (ping-pong).

Pure numpy; no ROS.
"""
from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, field
from typing import Optional, Tuple

import numpy as np

from nmpcb_common.geometry import Obstacle

# Time step of a path walker's velocity, as a difference of its offsets [s].
_VELOCITY_STEP = 1e-3
# What a walker does at its path's end.
AT_END = ('stop', 'loop', 'reverse')


@dataclass(frozen=True)
class MovingObstacle:
    """A shape (where it starts) and its motion: `velocity`, or `path` with `speed` and `at_end`."""

    shape: Obstacle
    velocity: Optional[np.ndarray] = None
    path: Optional[np.ndarray] = None
    speed: float = 0.0
    at_end: str = 'stop'
    delay: float = 0.0
    # The route the reference point walks (start, path points, and the way back for a loop),
    # from its start, and the distance along it at each of its points: plain floats, since the
    # simulator asks at every physics step and numpy costs several times more on two numbers.
    _route: Tuple[Tuple[float, float], ...] = field(init=False, repr=False, compare=False)
    _along: Tuple[float, ...] = field(init=False, repr=False, compare=False)
    _velocity: Tuple[float, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if (self.velocity is None) == (self.path is None):
            raise ValueError('a moving obstacle needs either a velocity or a path')
        if not (np.isfinite(self.delay) and self.delay >= 0):
            raise ValueError(f'delay must be a finite number >= 0, got {self.delay!r}')
        if self.velocity is not None:
            velocity = np.asarray(self.velocity, dtype=float).reshape(2)
            if not np.isfinite(velocity).all():
                raise ValueError('velocity must be finite')
            object.__setattr__(self, 'velocity', velocity)
            object.__setattr__(self, '_velocity', tuple(velocity.tolist()))
            return
        if self.at_end not in AT_END:
            raise ValueError(f'at_end must be one of {", ".join(AT_END)}, got {self.at_end!r}')
        if not (np.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f'a path needs a positive speed, got {self.speed!r}')
        path = np.asarray(self.path, dtype=float).reshape(-1, 2)
        if not len(path) or not np.isfinite(path).all():
            raise ValueError('a path needs at least one finite [x, y] point')
        object.__setattr__(self, 'path', path)
        route = np.vstack([self.reference, path] + ([self.reference] if self.at_end == 'loop' else []))
        route = route - route[0]
        legs = np.hypot(*np.diff(route, axis=0).T)
        if legs.sum() <= 0:
            raise ValueError('a path must lead away from where the obstacle starts')
        keep = np.concatenate([[True], legs > 0])      # a point walked to twice in a row is one point
        object.__setattr__(self, '_route', tuple(map(tuple, route[keep].tolist())))
        object.__setattr__(self, '_along', tuple(np.concatenate([[0.0], np.cumsum(legs[legs > 0])]).tolist()))

    @property
    def reference(self) -> np.ndarray:
        """Return the point of the shape that walks the path: a circle's centre, a polygon's vertex mean."""
        return self.shape.centroid

    def offset(self, t: float) -> np.ndarray:
        """Return the displacement (2,) of the shape at time `t` from where it starts."""
        return np.array(self.offset_xy(t))

    def offset_xy(self, t: float) -> Tuple[float, float]:
        """Return the displacement at time `t` as two floats (what the simulator asks at every physics step)."""
        moving = max(0.0, t - self.delay)
        if self.velocity is not None:
            return self._velocity[0] * moving, self._velocity[1] * moving
        along, route = self._along, self._route
        length = along[-1]
        walked = self.speed * moving
        if self.at_end == 'stop':
            walked = min(walked, length)
        elif self.at_end == 'loop':
            walked %= length
        else:
            walked %= 2 * length
            walked = 2 * length - walked if walked > length else walked
        leg = min(bisect_right(along, walked), len(along) - 1)     # the leg from point leg - 1 to point leg
        (x0, y0), (x1, y1) = route[leg - 1], route[leg]
        part = (walked - along[leg - 1]) / (along[leg] - along[leg - 1])
        return x0 + part * (x1 - x0), y0 + part * (y1 - y0)

    def velocity_at(self, t: float) -> np.ndarray:
        """Return the velocity (2,) at time `t` [m/s]: zero before the delay and once stopped.

        Along a path it is the displacement over the next millisecond (exact but within a
        millisecond of the path's corners, where it blends the two legs).
        """
        if self.velocity is not None:
            return self.velocity.copy() if t >= self.delay else np.zeros(2)
        return (self.offset(t + _VELOCITY_STEP) - self.offset(t)) / _VELOCITY_STEP

    def at(self, t: float) -> Obstacle:
        """Return the shape where it is at time `t`."""
        return self.shape.translated(self.offset(t))
