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

import math
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from nmpcb_common.scenario import Scenario
from nmpcb_common.search import SearchParams, grid_path, smooth_path
from nmpcb_common.vehicle import VehicleParams
from nmpcb_sim.world import Outcome, SimParams, Simulator


@dataclass(frozen=True)
class ExpertParams:
    search: SearchParams = SearchParams()  # the A* search and the smoothing of its path
    retry_inflations: tuple = (2.5, 3.5)   # tried in turn when a run fails: wider berths [m]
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
        """Return the same expert for a world (and car) `scale` times the paper's.

        It drives at `cruise_speed`: every length scaled, the speed floor and lateral
        acceleration with the cruise speed (the same profile in the car's own terms).
        """
        speed_ratio = cruise_speed / self.cruise_speed
        s = self.search
        search = replace(s, resolution=s.resolution * scale, inflation=s.inflation * scale,
                         preferred_clearance=s.preferred_clearance * scale,
                         smoothing_window=s.smoothing_window * scale)
        return replace(self, search=search, retry_inflations=tuple(r * scale for r in self.retry_inflations),
                       path_step=self.path_step * scale, lookahead=self.lookahead * scale, cruise_speed=cruise_speed,
                       lateral_accel=self.lateral_accel * speed_ratio ** 2 / scale,
                       min_speed=self.min_speed * speed_ratio, min_clearance=self.min_clearance * scale)


@dataclass
class ExpertResult:
    trajectory: Optional[np.ndarray]   # (T, 3) [x, y, theta] every control period; None if dropped
    outcome: str                       # simulator outcome, or 'no_path' / 'too_close'
    min_clearance: float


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
    """Return the first kept run over the inflations (`inflation`, then `retry_inflations`).

    A path through a tight gap that the car's swinging front cannot make is retried with a
    wider berth.
    """
    result = ExpertResult(None, 'no_path', float('nan'))
    search = params.search
    for inflation in (search.inflation, *params.retry_inflations):
        attempt = replace(search, inflation=inflation,
                          preferred_clearance=max(search.preferred_clearance, inflation + 1.0))
        points = grid_path(scenario.start, scenario.goal, scenario.obstacles, scenario.bounds, attempt,
                           params.turn_radius_factor * vehicle.min_turning_radius)
        if points is None:
            continue
        result = track(scenario, vehicle, smooth_path(points, search.smoothing_window, params.path_step), params)
        if result.trajectory is not None:
            break
    return result
