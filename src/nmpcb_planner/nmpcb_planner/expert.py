"""The expert that makes the training trajectories (the paper used the RDA planner; this is ours).

Pure numpy, with full knowledge of the obstacles:

1. A* on a grid over the scenario's bounds (8-connected). Cells whose centre lies nearer than
   `inflation` to an obstacle are blocked (half the car's width plus a margin, for the
   rear-axle path), and cells nearer than `preferred_clearance` cost more, so that the path
   keeps to the middle of gaps.
2. The cell path is smoothed (moving average) and resampled.
3. The car drives it in the simulator (`nmpcb_sim.world.Simulator`, the bicycle model with its
   acceleration, steering and steering-rate limits) under a pure-pursuit tracker with a speed
   profile, so the recorded trajectory is kinematically feasible by construction. Its turns
   are kept wider than the car's tightest (`turn_radius_factor`), so that Dubins curves
   between points of it exist without loops.
4. The run is kept only if the simulator reports the goal reached and the true footprint kept
   at least `min_clearance` from every obstacle; collided and truncated runs are dropped, as
   in the paper.
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, replace
from typing import Optional, Sequence

import numpy as np

from nmpcb_sim.geometry import Obstacle
from nmpcb_sim.scenario import Scenario
from nmpcb_sim.vehicle import VehicleParams
from nmpcb_sim.world import Outcome, SimParams, Simulator

_NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


@dataclass(frozen=True)
class ExpertParams:
    resolution: float = 0.75           # A* cell size [m]
    inflation: float = 1.5             # blocked within this distance of an obstacle [m]
    retry_inflations: tuple = (2.5, 3.5)   # tried in turn when a run fails: wider berths [m]
    preferred_clearance: float = 4.0   # cells nearer than this cost more [m]
    clearance_weight: float = 4.0      # extra cost per cell at the inflation boundary
    start_circle_fraction: float = 0.9 # blocked part of the start's turning circles
    smoothing_window: float = 3.0      # moving-average window along the path [m]
    path_step: float = 0.25            # resampling of the smoothed path [m]
    lookahead: float = 5.0             # pure-pursuit lookahead [m]
    cruise_speed: float = 3.0          # [m/s]
    lateral_accel: float = 1.5         # speed profile: v^2 kappa <= this [m/s^2]
    min_speed: float = 0.5             # floor of the speed profile [m/s]
    turn_radius_factor: float = 1.3    # tightest tracker turn as a multiple of the car's minimum
    control_period: float = 0.1        # tracker and recording period [s]
    physics_rate: float = 10.0         # simulator integration rate [Hz]: eq. (25) at the paper's 0.1 s
    min_clearance: float = 0.5         # keep only runs whose footprint stays this clear [m]

    def scaled(self, scale: float, cruise_speed: float) -> 'ExpertParams':
        """The same expert for a world (and car) `scale` times the paper's, driving at
        `cruise_speed`: every length scaled, the speed floor and lateral acceleration with the
        cruise speed (the same profile in the car's own terms)."""
        speed_ratio = cruise_speed / self.cruise_speed
        return replace(self, resolution=self.resolution * scale, inflation=self.inflation * scale,
                       retry_inflations=tuple(r * scale for r in self.retry_inflations),
                       preferred_clearance=self.preferred_clearance * scale,
                       smoothing_window=self.smoothing_window * scale, path_step=self.path_step * scale,
                       lookahead=self.lookahead * scale, cruise_speed=cruise_speed,
                       lateral_accel=self.lateral_accel * speed_ratio ** 2 / scale,
                       min_speed=self.min_speed * speed_ratio, min_clearance=self.min_clearance * scale)


@dataclass
class ExpertResult:
    trajectory: Optional[np.ndarray]   # (T, 3) [x, y, theta] every control period; None if dropped
    outcome: str                       # simulator outcome, or 'no_path' / 'too_close'
    min_clearance: float


def clearance_field(obstacles: Sequence[Obstacle], xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Signed distance (len(ys), len(xs)) from each grid point to the nearest obstacle."""
    px, py = np.meshgrid(xs, ys)
    points = np.column_stack([px.ravel(), py.ravel()])
    field = np.full(len(points), np.inf)
    for obstacle in obstacles:
        field = np.minimum(field, obstacle.signed_distance(points))
    return field.reshape(px.shape)


def grid_path(start: Sequence[float], goal: Sequence[float], obstacles: Sequence[Obstacle],
              bounds: Sequence[float], params: ExpertParams, turn_radius: float = 0.0) -> Optional[np.ndarray]:
    """A* from the start pose [x, y, theta] to the goal position over bounds [x_min, y_min,
    x_max, y_max] on the clearance-weighted grid; world points (K, 2) or None. The two circles
    of `turn_radius` tangent to the start heading are blocked too: the car cannot reach their
    insides going forward, so the path leaves the start the way it can."""
    x0, y0, x1, y1 = bounds
    res = params.resolution
    xs = np.arange(x0 + res / 2, x1, res)
    ys = np.arange(y0 + res / 2, y1, res)
    field = clearance_field(obstacles, xs, ys)
    closeness = np.clip((params.preferred_clearance - field) /
                        (params.preferred_clearance - params.inflation), 0.0, 1.0)
    cost = 1.0 + params.clearance_weight * closeness ** 2
    blocked = field < params.inflation
    if turn_radius > 0:
        sx, sy, sth = start
        px, py = np.meshgrid(xs, ys)
        for side in (-1.0, 1.0):
            cx, cy = sx - side * turn_radius * math.sin(sth), sy + side * turn_radius * math.cos(sth)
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
    """Moving average over `window` metres of arc length, endpoints kept, resampled every `step`."""
    dense = _resample(points, step)
    half = max(int(round(window / step / 2)), 1)
    padded = np.vstack([np.repeat(dense[:1], half, axis=0), dense, np.repeat(dense[-1:], half, axis=0)])
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    smoothed = np.column_stack([np.convolve(padded[:, k], kernel, mode='valid') for k in range(2)])
    return _resample(smoothed, step)


def _resample(points: np.ndarray, step: float) -> np.ndarray:
    seg = np.hypot(*np.diff(points, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-9])
    s, points = s[keep], points[keep]
    samples = np.append(np.arange(0.0, s[-1], step), s[-1])
    return np.column_stack([np.interp(samples, s, points[:, 0]), np.interp(samples, s, points[:, 1])])


def _curvature(path: np.ndarray, step: float) -> np.ndarray:
    """|curvature| at each path point from the heading change over neighbouring points."""
    heading = np.unwrap(np.arctan2(*np.diff(path, axis=0)[:, ::-1].T))
    kappa = np.abs(np.gradient(heading)) / step if len(heading) > 1 else np.zeros(len(heading))
    return np.append(kappa, kappa[-1:] if len(kappa) else [0.0])


def track(scenario: Scenario, vehicle: VehicleParams, path: np.ndarray,
          params: ExpertParams) -> ExpertResult:
    """Drive the path with pure pursuit in the simulator; the recorded poses, or a reason to drop."""
    sim = Simulator(scenario, vehicle, SimParams(physics_rate=params.physics_rate))
    step = params.path_step
    kappa = _curvature(path, step)
    # Slow down ahead of curves: the tightest curvature within the lookahead sets the speed.
    window = max(int(params.lookahead / step), 1)
    kappa_ahead = np.array([kappa[i:i + window].max() for i in range(len(kappa))])
    profile = np.clip(np.sqrt(params.lateral_accel / np.maximum(kappa_ahead, 1e-6)),
                      params.min_speed, params.cruise_speed)
    remaining = step * (len(path) - 1 - np.arange(len(path)))
    profile = np.minimum(profile, np.maximum(np.sqrt(2 * 0.5 * vehicle.max_accel * remaining),
                                             params.min_speed))
    max_curvature = 1.0 / (params.turn_radius_factor * vehicle.min_turning_radius)
    search = max(int(2 * params.lookahead / step), 2)
    nearest = 0
    poses = [np.array([sim.state[0], sim.state[1], sim.state[3]])]
    while sim.outcome is Outcome.RUNNING:
        x, y, v, theta = sim.state
        ahead = path[nearest:nearest + search]
        nearest += int(np.argmin(np.hypot(ahead[:, 0] - x, ahead[:, 1] - y)))
        target = path[min(nearest + int(params.lookahead / step), len(path) - 1)]
        dx, dy = target[0] - x, target[1] - y
        alpha = math.atan2(dy, dx) - theta
        distance = max(math.hypot(dx, dy), 1e-6)
        curvature = float(np.clip(2.0 * math.sin(alpha) / distance, -max_curvature, max_curvature))
        speed = float(profile[nearest])
        sim.command(speed, speed * curvature)
        sim.step(params.control_period)
        poses.append(np.array([sim.state[0], sim.state[1], sim.state[3]]))
    trajectory = np.array(poses)
    if sim.outcome is not Outcome.GOAL_REACHED:
        return ExpertResult(None, sim.outcome.value, float(sim.min_clearance))
    if sim.min_clearance < params.min_clearance:
        return ExpertResult(None, 'too_close', float(sim.min_clearance))
    return ExpertResult(trajectory, sim.outcome.value, float(sim.min_clearance))


def expert_trajectory(scenario: Scenario, vehicle: VehicleParams,
                      params: ExpertParams = ExpertParams()) -> ExpertResult:
    """The first kept run over the inflations (`inflation`, then `retry_inflations`): a path
    through a tight gap that the car's swinging front cannot make is retried with a wider berth."""
    result = ExpertResult(None, 'no_path', float('nan'))
    for inflation in (params.inflation, *params.retry_inflations):
        attempt = replace(params, inflation=inflation,
                          preferred_clearance=max(params.preferred_clearance, inflation + 1.0))
        points = grid_path(scenario.start, scenario.goal, scenario.obstacles, scenario.bounds, attempt,
                           params.turn_radius_factor * vehicle.min_turning_radius)
        if points is None:
            continue
        result = track(scenario, vehicle, smooth_path(points, params.smoothing_window, params.path_step),
                       attempt)
        if result.trajectory is not None:
            break
    return result
