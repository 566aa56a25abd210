"""What the network reads and predicts, in the scene frame (see grid.py).

It is shared by training and the planner at run time. Pure numpy.

* the reference path: the Dubins curve start -> goal, `dubins_points` poses evenly spaced in arc
  length, as scene features [x, y, cos, sin];
* the obstacle grid (grid.rasterize);
* the goal, as scene features (always x = 1, y = 0; the heading varies);
* the path so far: the car's poses every `tick` of arc length (scene units), one decoder step
  each. Ticks in arc length rather than time keep the numbers the same for any speed;
* the label: the pose `lookahead_ticks` ticks further along the expert path, as the
  displacement from the current pose divided by the lookahead distance, and (cos, sin) of its
  heading.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict

import numpy as np

from nmpcb_common.scenario import Scenario
from nmpcb_planner.dubins import shortest_path
from nmpcb_planner.grid import GridParams, SceneFrame, rasterize


@dataclass(frozen=True)
class EncodingParams:
    tick: float = 0.02                # decoder step: arc length in units of the start-goal distance
    lookahead_ticks: int = 6          # N_pred: the target lies this many ticks ahead
    dubins_points: int = 32           # poses of the reference Dubins curve fed to the encoder
    radius_factor: float = 1.2        # Dubins turning radius as a multiple of the car's minimum
    min_scene_length: float = 1e-3    # floor of the start-goal distance [m], avoids dividing by 0
    grid: GridParams = GridParams()

    @property
    def lookahead(self) -> float:
        """Lookahead distance in scene units."""
        return self.tick * self.lookahead_ticks


def reference_features(frame: SceneFrame, start, goal, radius: float, points: int) -> np.ndarray:
    """Return the Dubins curve start -> goal as (points, 4) scene features."""
    path = shortest_path(start, goal, radius)
    return frame.poses_to_features(path.poses_at(np.linspace(0.0, path.length, points)))


def resample_by_arc_length(trajectory: np.ndarray, step: float) -> np.ndarray:
    """Poses (T, 3) every `step` metres along a trajectory's path, the last pose included."""
    xy = trajectory[:, :2]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    keep = np.concatenate([[True], np.diff(s) > 1e-9])
    s, trajectory = s[keep], trajectory[keep]
    samples = np.append(np.arange(0.0, s[-1], step), s[-1]) if s[-1] > 0 else np.array([0.0])
    heading = np.unwrap(trajectory[:, 2])
    return np.column_stack([np.interp(samples, s, trajectory[:, 0]), np.interp(samples, s, trajectory[:, 1]),
                            np.interp(samples, s, heading)])


def decode_target(current: np.ndarray, output: np.ndarray, params: EncodingParams) -> np.ndarray:
    """Scene features of the target from the current pose's features and the network's output."""
    return np.concatenate([current[:2] + params.lookahead * output[:2], output[2:4]])


def training_example(scenario: Scenario, trajectory: np.ndarray, turning_radius: float,
                     params: EncodingParams) -> Dict[str, np.ndarray]:
    """One instance as the network's inputs and labels (float32).

    These are reference (K, 4), grid (cells, cells), goal (4,), path (T, 4) and targets (T, 4).
    """
    start, goal = np.asarray(scenario.start, float), np.asarray(scenario.goal, float)
    frame = SceneFrame(start, goal, params.min_scene_length)
    radius = params.radius_factor * turning_radius
    ticks = resample_by_arc_length(trajectory, params.tick * frame.length)
    path = frame.poses_to_features(ticks)
    ahead = np.minimum(np.arange(len(path)) + params.lookahead_ticks, len(path) - 1)
    targets = np.column_stack([(path[ahead, :2] - path[:, :2]) / params.lookahead, path[ahead, 2:]])
    return {'reference': reference_features(frame, start, goal, radius, params.dubins_points).astype(np.float32),
            'grid': rasterize(scenario.obstacles, frame, params.grid),
            'goal': frame.poses_to_features(goal)[0].astype(np.float32),
            'path': path.astype(np.float32),
            'targets': targets.astype(np.float32)}
