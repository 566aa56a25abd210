"""Deadlock recovery: a car that stops coming nearer its goal backs out and takes a route around.

Pure numpy; no ROS. The planner asks `Recovery.step` each planning step; it answers None while
the car makes progress (the planner plans as usual) and takes over when it does not:

- **Progress**: the car must come `progress_distance` nearer the goal within every
  `progress_window` (a stall fails this, and so does a loop).
- **Backing out**: along the car's axis, at `reverse_speed`, while the footprint keeps
  `reverse_clearance` from every obstacle, until a route leaves the way the car faces (looked
  for every `route_look_spacing` of travel) or `reverse_distance` is backed; the controller
  checks every command against its certified stop, in reverse as forwards.
- **A route**: A* over the obstacles the planner is given (perception's memory included) keeps
  the rear axle half the car's width plus `route_clearance` from them where it can, leaving
  the way the car faces where it can. It becomes the plan, at `route_speed`, slower where it
  turns (`route_lateral_accel`). It is searched again when the obstacles block it or the car
  strays from it, and followed until the car is `clear_distance` nearer the goal than where it
  got stuck; then the planner plans again.
- **Unreachable**: no route at all, even as tight as the car itself, when the deadlock is
  found (or later): the goal is given up and the car holds still; the route is searched again
  every `route_replan_period`, in case the obstacles change.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from nmpcb_common.geometry import Obstacle, clearance
from nmpcb_common.params import param
from nmpcb_common.plan import Plan
from nmpcb_common.search import SearchParams, grid_path, smooth_path
from nmpcb_common.vehicle import VehicleParams

NORMAL, REVERSE, ROUTE, UNREACHABLE = 'normal', 'reverse', 'route', 'unreachable'


@dataclass(frozen=True)
class RecoveryParams:
    enabled: bool = param(True, '', 'detect deadlocks and recover from them (off: the planner alone)')
    progress_window: float = param(8.0, 's', 'a deadlock: the car came no nearer the goal by progress_distance in '
                                   'this long (a stall or a loop)')
    progress_distance: float = param(1.0, 'm', 'the approach to the goal that counts as progress')
    reverse_distance: float = param(8.0, 'm', 'how far the car backs out of a deadlock, at most: it stops as soon as '
                                    'a route leaves the way it faces')
    reverse_speed: float = param(1.0, 'm/s', "speed of backing out (at most the car's reverse limit)")
    reverse_clearance: float = param(0.3, 'm', 'the footprint keeps this from obstacles along the way back')
    route_clearance: float = param(0.6, 'm', "the route's rear axle keeps half the car's width plus this from "
                                   'obstacles where it can')
    route_resolution: float = param(0.5, 'm', 'cell size of the route search')
    route_margin: float = param(10.0, 'm', 'the route search covers the box around car and goal grown by this')
    route_look_spacing: float = param(1.0, 'm', 'backing out, a route is looked for after every this much travel')
    route_speed: float = param(2.0, 'm/s', 'cruise speed along the route')
    route_lateral_accel: float = param(1.0, 'm/s^2', 'the speed along the route keeps v^2 times its curvature '
                                       'below this')
    route_deviation: float = param(3.0, 'm', 'a car this far from its route searches it again')
    route_replan_period: float = param(2.0, 's', 'the route is checked against the obstacles (and, with none, searched '
                                       'again) this often')
    clear_distance: float = param(10.0, 'm', 'the route is followed until the car is this much nearer the goal than '
                                  'where it got stuck')

    def __post_init__(self):
        for name in ('progress_window', 'progress_distance', 'reverse_speed', 'route_resolution',
                     'route_look_spacing', 'route_speed', 'route_lateral_accel', 'route_deviation',
                     'route_replan_period', 'clear_distance'):
            if not getattr(self, name) > 0:
                raise ValueError(f'recovery.{name} must be positive, got {getattr(self, name)}')
        if min(self.reverse_distance, self.reverse_clearance, self.route_clearance, self.route_margin) < 0:
            raise ValueError('recovery distances and clearances must not be negative')


@dataclass
class RecoveryStep:
    source: str       # reverse | route | unreachable
    plan: Plan


class Recovery:
    """The recovery state of one episode (one goal); `reset()` starts the next."""

    def __init__(self, params: RecoveryParams, vehicle: VehicleParams, turning_radius: float,
                 goal_decel: float, path_step: float):
        self.params, self.vehicle = params, vehicle
        self.turning_radius, self.goal_decel, self.path_step = turning_radius, goal_decel, path_step
        self.deadlocks = 0              # deadlocks detected (all episodes)
        self.reset()

    def reset(self) -> None:
        self.mode = NORMAL
        self._best = math.inf           # nearest the car came to the goal since the last progress
        self._best_time = -math.inf
        self._stuck_distance = math.inf
        self._route: Optional[np.ndarray] = None
        self._route_time = -math.inf
        self._reverse_from: Optional[np.ndarray] = None
        self._reverse_length = 0.0
        self._next_look = 0.0

    # --- the step ---------------------------------------------------------------------------

    def step(self, pose: np.ndarray, goal: np.ndarray, obstacles: Sequence[Obstacle],
             t: float) -> Optional[RecoveryStep]:
        """Return what the recovery drives from `pose` at time t, or None while the planner plans as usual."""
        p = self.params
        if not p.enabled:
            return None
        distance = float(np.hypot(*(goal[:2] - pose[:2])))
        if self.mode == NORMAL:
            if not self._stuck(distance, t):
                return None
            self._deadlock(pose, goal, distance, obstacles, t)
        elif distance <= self._stuck_distance - p.clear_distance:
            self.mode = NORMAL
            self._restart_watch(distance, t)
            return None
        elif self.mode == ROUTE and self._stuck(distance, t):
            self._deadlock(pose, goal, distance, obstacles, t)
        if self.mode == REVERSE:
            backed = float(np.dot(self._reverse_from[:2] - pose[:2],
                                  [np.cos(self._reverse_from[2]), np.sin(self._reverse_from[2])]))
            if backed >= self._next_look:
                # Far enough back once a route leaves the way the car faces.
                self._next_look = backed + p.route_look_spacing
                route = self._search(pose, goal, obstacles, forward_only=True)
                if route is not None:
                    self._follow(route, distance, t)
            if self.mode == REVERSE and backed < self._reverse_length - self.path_step:
                return RecoveryStep(REVERSE, self._reverse_plan(pose, self._reverse_length - backed, t))
            if self.mode == REVERSE:
                self._search_again(pose, goal, obstacles, distance, t)
        elif t - self._route_time >= p.route_replan_period and (
                self.mode == UNREACHABLE or self._blocked(obstacles) or self._off_route(pose)):
            self._search_again(pose, goal, obstacles, distance, t)
        if self.mode == UNREACHABLE:
            return RecoveryStep(UNREACHABLE, Plan.hold(pose, t))
        return RecoveryStep(ROUTE, self._route_plan(pose, t))

    def _deadlock(self, pose: np.ndarray, goal: np.ndarray, distance: float, obstacles, t: float) -> None:
        """Give the goal up when no route reaches it at all; else start backing out."""
        self.deadlocks += 1
        self._stuck_distance = min(self._stuck_distance, distance) if self.mode == ROUTE else distance
        self._restart_watch(distance, t)
        if self._search(pose, goal, obstacles) is None:
            self.mode, self._route_time = UNREACHABLE, t
            return
        self._reverse_from, self._reverse_length = pose.copy(), self._clear_behind(pose, obstacles)
        self.mode, self._next_look = REVERSE, 0.0

    def _search_again(self, pose, goal, obstacles, distance: float, t: float) -> None:
        route = self._search(pose, goal, obstacles)
        if route is None:
            self.mode, self._route_time = UNREACHABLE, t
        else:
            self._follow(route, distance, t)

    def _follow(self, route: np.ndarray, distance: float, t: float) -> None:
        if self.mode != ROUTE:
            self._restart_watch(distance, t)
        self.mode, self._route, self._route_time = ROUTE, route, t

    # --- progress ---------------------------------------------------------------------------

    def _stuck(self, distance: float, t: float) -> bool:
        if distance <= self._best - self.params.progress_distance or not math.isfinite(self._best):
            self._restart_watch(distance, t)
        return t - self._best_time > self.params.progress_window

    def _restart_watch(self, distance: float, t: float) -> None:
        self._best, self._best_time = distance, t

    # --- backing out ------------------------------------------------------------------------

    def _clear_behind(self, pose: np.ndarray, obstacles) -> float:
        """Return how far the car can back out along its axis, its footprint clear of every obstacle."""
        p, veh = self.params, self.vehicle
        back = -np.array([np.cos(pose[2]), np.sin(pose[2])])
        near = [o for o in obstacles
                if np.hypot(*(o.centroid - pose[:2])) - o.bounding_radius
                <= p.reverse_distance + veh.footprint_radius + p.reverse_clearance]
        clear = 0.0
        for s in np.arange(self.path_step, p.reverse_distance + 1e-9, self.path_step):
            x, y = pose[:2] + s * back
            if near and clearance(veh.footprint(x, y, pose[2]), near) < p.reverse_clearance:
                break
            clear = s
        return clear

    def _reverse_plan(self, pose: np.ndarray, length: float, t: float) -> Plan:
        s = np.arange(0.0, length + 1e-9, self.path_step)
        back = -np.array([np.cos(pose[2]), np.sin(pose[2])])
        poses = np.column_stack([pose[0] + s * back[0], pose[1] + s * back[1], np.full(len(s), pose[2])])
        speed = min(self.params.reverse_speed, abs(self.vehicle.min_speed))
        return Plan.along(poses, s, speed, self.goal_decel, t0=t, reverse=True)

    # --- the route --------------------------------------------------------------------------

    def _search(self, pose: np.ndarray, goal: np.ndarray, obstacles,
                forward_only: bool = False) -> Optional[np.ndarray]:
        """Return the smoothed route from the car to the goal, or None when no search finds one.

        The search tries the way the car faces with the clearance; then (not `forward_only`) any
        way with it, then as tight as the car itself.
        """
        p, veh = self.params, self.vehicle
        ends = np.array([pose[:2], goal[:2]])
        bounds = np.concatenate([ends.min(axis=0) - p.route_margin, ends.max(axis=0) + p.route_margin])
        half = veh.width / 2
        attempts = [(half + p.route_clearance, self.turning_radius, True)]
        if not forward_only:
            attempts += [(half + p.route_clearance, 0.0, False), (half, 0.0, False)]
        for inflation, circles, forward in attempts:
            search = SearchParams(resolution=p.route_resolution, inflation=inflation,
                                  preferred_clearance=inflation + 1.0)
            points = grid_path(pose, goal, obstacles, bounds, search, circles, forward)
            if points is not None:
                return smooth_path(points, search.smoothing_window, self.path_step)
        return None

    def _blocked(self, obstacles) -> bool:
        """Whether an obstacle now lies on the route (within half the car's width of it)."""
        half = self.vehicle.width / 2
        return any(np.any(o.signed_distance(self._route) < half) for o in obstacles)

    def _off_route(self, pose: np.ndarray) -> bool:
        return float(np.min(np.hypot(*(self._route - pose[:2]).T))) > self.params.route_deviation

    def _route_plan(self, pose: np.ndarray, t: float) -> Plan:
        """Drive the route on from its point nearest the car, slower in its turns, to a stop at its end."""
        route = self._route
        rest = route[int(np.argmin(np.hypot(*(route - pose[:2]).T))):]
        if len(rest) < 3:
            return Plan.hold(pose, t)
        step = np.diff(rest, axis=0)
        heading = np.unwrap(np.arctan2(step[:, 1], step[:, 0]))
        s = np.concatenate([[0.0], np.cumsum(np.hypot(step[:, 0], step[:, 1]))])
        curvature = np.abs(np.gradient(heading, s[1:]))
        limits = np.sqrt(self.params.route_lateral_accel / np.maximum(np.append(curvature, curvature[-1]), 1e-6))
        poses = np.column_stack([rest, np.append(heading, heading[-1])])
        return Plan.along(poses, s, self.params.route_speed, self.goal_decel, t0=t, limits=limits)
