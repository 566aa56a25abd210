"""A* over an occupancy-cost grid around obstacles, and smoothing of the path it finds.

Pure numpy. Cells whose centre lies nearer than `inflation` to an obstacle are blocked, and
cells nearer than `preferred_clearance` cost more, so that the path keeps to the middle of gaps.
The expert that makes the planner's training data and RDA's global reference both search this way.
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from nmpcb_common.geometry import Obstacle

_NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


@dataclass(frozen=True)
class SearchParams:
    resolution: float = 0.75           # A* cell size [m]
    inflation: float = 1.5             # blocked within this distance of an obstacle [m]
    preferred_clearance: float = 4.0   # cells nearer than this cost more [m]
    clearance_weight: float = 4.0      # extra cost per cell at the inflation boundary
    start_circle_fraction: float = 0.9 # blocked part of the start's turning circles
    smoothing_window: float = 3.0      # moving-average window along the path [m]


def clearance_field(obstacles: Sequence[Obstacle], xs: np.ndarray, ys: np.ndarray,
                    reach: float = math.inf) -> np.ndarray:
    """Signed distance (len(ys), len(xs)) from each grid point to the nearest obstacle.

    Exact where it is below `reach`; elsewhere at least `reach` (inf where no obstacle is
    within reach of a point's cell window). Each obstacle is measured only on the grid points
    of its bounding box grown by `reach`: a route search over a world of 50 polygons measured
    every polygon at every point, 90 ms of its ~200 ms.
    """
    field = np.full((len(ys), len(xs)), np.inf)
    for obstacle in obstacles:
        grow = obstacle.bounding_radius + reach
        cx, cy = obstacle.centroid
        cols = slice(np.searchsorted(xs, cx - grow), np.searchsorted(xs, cx + grow, side='right'))
        rows = slice(np.searchsorted(ys, cy - grow), np.searchsorted(ys, cy + grow, side='right'))
        window = field[rows, cols]
        if window.size:
            px, py = np.meshgrid(xs[cols], ys[rows])
            distance = obstacle.signed_distance(np.column_stack([px.ravel(), py.ravel()]))
            np.minimum(window, distance.reshape(window.shape), out=window)
    return field


def grid_path(start: Sequence[float], goal: Sequence[float], obstacles: Sequence[Obstacle],
              bounds: Sequence[float], params: SearchParams, turn_radius: float = 0.0,
              forward: bool = False) -> Optional[np.ndarray]:
    """Run A* from the start pose [x, y, theta] to the goal position on the clearance-weighted grid.

    The grid covers bounds [x_min, y_min, x_max, y_max]; world points (K, 2) or None. The two
    circles of `turn_radius` tangent to the start heading are blocked too: the car cannot reach
    their insides going forward, so the path leaves the start the way it can. With `forward`,
    so is the circle of that radius behind the car, tangent to both: the path then leaves the
    way the car faces.
    """
    x0, y0, x1, y1 = bounds
    res = params.resolution
    xs = np.arange(x0 + res / 2, x1, res)
    ys = np.arange(y0 + res / 2, y1, res)
    # Cost and blocking read the clearance up to preferred_clearance only.
    field = clearance_field(obstacles, xs, ys, reach=max(params.preferred_clearance, params.inflation))
    closeness = np.clip((params.preferred_clearance - field) /
                        (params.preferred_clearance - params.inflation), 0.0, 1.0)
    cost = 1.0 + params.clearance_weight * closeness ** 2
    blocked = field < params.inflation
    if turn_radius > 0:
        sx, sy, sth = start
        px, py = np.meshgrid(xs, ys)
        centres = [(sx - side * turn_radius * math.sin(sth), sy + side * turn_radius * math.cos(sth))
                   for side in (-1.0, 1.0)]
        if forward:
            centres.append((sx - turn_radius * math.cos(sth), sy - turn_radius * math.sin(sth)))
        for cx, cy in centres:
            blocked |= np.hypot(px - cx, py - cy) < params.start_circle_fraction * turn_radius
    rows, cols = len(ys), len(xs)

    def cell(point):
        return (min(max(int((point[1] - y0) / res), 0), rows - 1),
                min(max(int((point[0] - x0) / res), 0), cols - 1))

    start_cell, goal_cell = cell(start), cell(goal)
    # The endpoints lie clear of obstacles by the generator's contract; unblock them in case
    # the inflation reaches them.
    blocked[start_cell] = blocked[goal_cell] = False
    cost_list = cost.tolist()
    blocked_list = blocked.tolist()
    best = {start_cell: 0.0}
    parent = {start_cell: None}
    gr, gc = goal_cell
    frontier = [(math.hypot(start_cell[0] - gr, start_cell[1] - gc), start_cell)]
    closed = set()
    while frontier:
        _, current = heapq.heappop(frontier)
        if current == goal_cell:
            break
        if current in closed:
            continue
        closed.add(current)
        r, c = current
        here = cost_list[r][c]
        base = best[current]
        for dr, dc in _NEIGHBOURS:
            nr, nc = r + dr, c + dc
            if not (0 <= nr < rows and 0 <= nc < cols) or blocked_list[nr][nc]:
                continue
            step = (1.4142135623730951 if dr and dc else 1.0) * 0.5 * (here + cost_list[nr][nc])
            candidate = base + step
            if candidate < best.get((nr, nc), math.inf):
                best[(nr, nc)] = candidate
                parent[(nr, nc)] = current
                heapq.heappush(frontier, (candidate + math.hypot(nr - gr, nc - gc), (nr, nc)))
    if goal_cell not in parent:
        return None
    cells = []
    node = goal_cell
    while node is not None:
        cells.append(node)
        node = parent[node]
    cells.reverse()
    points = np.array([[xs[c], ys[r]] for r, c in cells])
    points[0], points[-1] = start[:2], goal[:2]
    return points


def smooth_path(points: np.ndarray, window: float, step: float) -> np.ndarray:
    """Smooth by a moving average over `window` metres of arc length, endpoints kept, resampled every `step`."""
    dense = resample_path(points, step)
    half = max(int(round(window / step / 2)), 1)
    padded = np.vstack([np.repeat(dense[:1], half, axis=0), dense, np.repeat(dense[-1:], half, axis=0)])
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    smoothed = np.column_stack([np.convolve(padded[:, k], kernel, mode='valid') for k in range(2)])
    return resample_path(smoothed, step)


def resample_path(points: np.ndarray, step: float) -> np.ndarray:
    """Return the polyline's points every `step` metres of arc length, its end included."""
    seg = np.hypot(*np.diff(points, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-9])
    s, points = s[keep], points[keep]
    samples = np.append(np.arange(0.0, s[-1], step), s[-1])
    return np.column_stack([np.interp(samples, s, points[:, 0]), np.interp(samples, s, points[:, 1])])
