"""The scene frame the network sees, and the obstacle grid drawn in it.

Pure numpy. The scene frame makes every problem look the same at any world scale:

* origin at the episode's start position, x axis towards the goal, lengths divided by the
  start-goal distance D (so the goal always lies at (1, 0));
* headings measured from the start-goal direction and fed as (cos, sin).

The grid is a `cells` x `cells` window of that frame, x in [x_min, x_min + extent] and y in
[-extent/2, extent/2] (defaults: x in [-0.25, 1.25], y in [-0.75, 0.75], i.e. 1.5 D square
with the start-goal segment along its middle). Row i runs along y, column j along x. A cell is
1 when an obstacle, grown by half a cell, covers the cell's centre: that keeps obstacles
thinner than a cell visible; polygons are grown by their halfspaces (a little more at corners).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from nmpcb_common.geometry import Circle, Obstacle


@dataclass(frozen=True)
class GridParams:
    cells: int = 50              # the paper's 50 x 50 x 1 map
    extent: float = 1.5          # window side, in units of the start-goal distance
    x_min: float = -0.25         # window's near edge along the start-goal axis, same units

    @property
    def cell_size(self) -> float:
        return self.extent / self.cells


class SceneFrame:
    """World <-> scene coordinates for one episode (start position, goal position)."""

    def __init__(self, start_xy, goal_xy, min_length: float):
        start_xy = np.asarray(start_xy, dtype=float)[:2]
        goal_xy = np.asarray(goal_xy, dtype=float)[:2]
        delta = goal_xy - start_xy
        self.origin = start_xy
        self.length = max(float(np.hypot(*delta)), min_length)
        self.heading = float(np.arctan2(delta[1], delta[0]))
        c, s = np.cos(self.heading), np.sin(self.heading)
        self.rotation = np.array([[c, -s], [s, c]])     # scene axes expressed in the world

    def points_to_scene(self, points: np.ndarray) -> np.ndarray:
        return (np.asarray(points, dtype=float).reshape(-1, 2) - self.origin) @ self.rotation / self.length

    def points_to_world(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points, dtype=float).reshape(-1, 2) * self.length @ self.rotation.T + self.origin

    def poses_to_features(self, poses: np.ndarray) -> np.ndarray:
        """World poses (M, 3) [x, y, theta] -> scene features (M, 4) [x, y, cos, sin]."""
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        xy = self.points_to_scene(poses[:, :2])
        rel = poses[:, 2] - self.heading
        return np.column_stack([xy, np.cos(rel), np.sin(rel)])

    def features_to_poses(self, features: np.ndarray) -> np.ndarray:
        """Scene features (M, 4) -> world poses (M, 3); the heading from atan2(sin, cos)."""
        features = np.asarray(features, dtype=float).reshape(-1, 4)
        xy = self.points_to_world(features[:, :2])
        theta = np.arctan2(features[:, 3], features[:, 2]) + self.heading
        return np.column_stack([xy, np.arctan2(np.sin(theta), np.cos(theta))])


def rasterize(obstacles: Sequence[Obstacle], frame: SceneFrame, params: GridParams = GridParams()) -> np.ndarray:
    """Occupancy grid (cells, cells) float32 of the obstacles in the frame's window."""
    n = params.cells
    grid = np.zeros((n, n), dtype=np.float32)
    size = params.cell_size
    grow = size / 2
    x0, y0 = params.x_min, -params.extent / 2
    centres = x0 + (np.arange(n) + 0.5) * size, y0 + (np.arange(n) + 0.5) * size
    c, s = np.cos(frame.heading), np.sin(frame.heading)
    (ox, oy), scale = frame.origin, frame.length
    for obstacle in obstacles:
        # Scalar work in plain floats: numpy's per-call cost dominates on arrays this small.
        wx, wy = obstacle.centroid
        cx, cy = ((wx - ox) * c + (wy - oy) * s) / scale, (-(wx - ox) * s + (wy - oy) * c) / scale
        reach = obstacle.bounding_radius / scale + grow
        j0, j1 = max(int((cx - reach - x0) / size), 0), min(int((cx + reach - x0) / size) + 1, n)
        i0, i1 = max(int((cy - reach - y0) / size), 0), min(int((cy + reach - y0) / size) + 1, n)
        if j0 >= j1 or i0 >= i1:
            continue
        px = centres[0][None, j0:j1]
        py = centres[1][i0:i1, None]
        if isinstance(obstacle, Circle):
            r = obstacle.radius / scale + grow
            inside = (px - cx) ** 2 + (py - cy) ** 2 <= r * r
        else:
            # A p <= b in the world becomes (A R) q <= (b - A origin) / D in the scene.
            a = obstacle.A @ frame.rotation
            b = (obstacle.b - obstacle.A @ frame.origin) / scale
            excess = a[:, 0, None, None] * px + a[:, 1, None, None] * py - b[:, None, None]
            inside = excess.max(axis=0) <= grow
        grid[i0:i1, j0:j1] += inside
    np.minimum(grid, 1.0, out=grid)
    return grid
