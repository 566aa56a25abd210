"""Deadlock recovery: a car that stops coming nearer its goal backs out and takes a route around.

Pure numpy; no ROS. The planner asks `Recovery.step` each planning step; it answers None while
the car makes progress (the planner plans as usual) and takes over when it does not:

- **Progress**: the car must come `progress_distance` nearer the goal within every
  `progress_window` (a stall fails this, and so does a loop).
- **Backing out**: along the car's axis, at `reverse_speed`, while the footprint keeps
  `reverse_clearance` from every obstacle, until a route leaves the way the car faces and the
  car can drive it (looked for every `route_look_spacing` of travel), or `reverse_distance` is
  backed, or the car has not backed `progress_distance` further within `progress_window`. The
  way is drawn the planner's goal tolerance longer (where clear), since a controller holds the
  car within its tolerance of a plan's end. The controller checks every command against its
  certified stop, in reverse as forwards.
- **What the route search knows** (`ObstacleMemory`): the obstacles the planner is given
  (perception's memory), and for `route_memory_time` those perception has let go. Perception
  keeps what it saw for seconds and within its range: a search over that alone finds a way
  through every side it has forgotten, and never learns that no way exists.
- **A route**: A* over the obstacles the route search knows keeps
  the rear axle half the car's width plus `route_clearance` from them where it can, leaving
  the way the car faces where it can. An A* route turns on the spot where the car cannot, so
  it is redrawn as Dubins hops from the car's pose (turns of `route_turn_margin` times the
  tightest, the footprint `route_clearance` clear, no hop turning back on itself by more than
  half a turn: no loops); backing out goes on until that succeeds.
  The route becomes the plan, at `route_speed`, slower where it turns (`route_lateral_accel`).
  It is searched again when the obstacles block it or the car strays from it, and followed
  until the car is `clear_distance` nearer the goal than where it got stuck; then the planner
  plans again.
- **A blocked way**: where the planner has no usable target of its own and its way to the goal
  is not `route_clearance` clear (`route_round_blocked_goal`), the car follows a route it can
  drive at once, without a deadlock or backing out, until the planner has a usable target again
  (`release`); where it can drive none, the planner's way stands (looked for again after
  `route_replan_period`).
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
from nmpcb_common.search import SearchParams, grid_path, resample_path, smooth_path
from nmpcb_common.vehicle import VehicleParams
from nmpcb_planner.dubins import candidate_paths, turn_and_straight

NORMAL, REVERSE, ROUTE, UNREACHABLE = 'normal', 'reverse', 'route', 'unreachable'
# A hop that turns back on itself by more than half a turn loops: a geometric fact, not a tunable.
LOOP_TURN = math.pi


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
    route_turn_margin: float = param(1.2, '', "the route the car drives turns at this many times the car's tightest "
                                     'radius at most')
    route_join_distance: float = param(20.0, 'm', 'the route is redrawn as Dubins hops of at most this far along it')
    route_detour: float = param(1.5, '', 'a hop after the first is at most this many times the stretch of route it '
                                'replaces (no loops)')
    route_speed: float = param(2.0, 'm/s', 'cruise speed along the route')
    route_lateral_accel: float = param(1.0, 'm/s^2', 'the speed along the route keeps v^2 times its curvature '
                                       'below this')
    route_deviation: float = param(3.0, 'm', 'a car this far from its route searches it again')
    route_replan_period: float = param(2.0, 's', 'the route is checked against the obstacles (and, with none, searched '
                                       'again) this often')
    clear_distance: float = param(10.0, 'm', 'the route is followed until the car is this much nearer the goal than '
                                  'where it got stuck')
    route_memory_time: float = param(60.0, 's', 'the route search also knows, for this long, the obstacles perception '
                                     'has let go (none judged moving); 0 = only what perception holds')
    route_round_blocked_goal: bool = param(True, '', 'where the planner has no usable target and the way to the goal '
                                           'is blocked, follow a route round at once (off: that way, until a deadlock)')

    def __post_init__(self):
        for name in ('progress_window', 'progress_distance', 'reverse_speed', 'route_resolution',
                     'route_look_spacing', 'route_join_distance', 'route_speed', 'route_lateral_accel',
                     'route_deviation', 'route_replan_period', 'clear_distance'):
            if not getattr(self, name) > 0:
                raise ValueError(f'recovery.{name} must be positive, got {getattr(self, name)}')
        if min(self.reverse_distance, self.reverse_clearance, self.route_clearance, self.route_margin,
               self.route_memory_time) < 0:
            raise ValueError('recovery distances and clearances must not be negative')
        if not self.route_detour >= 1.0:
            raise ValueError(f'recovery.route_detour must be at least 1, got {self.route_detour}')
        if not self.route_turn_margin >= 1.0:
            raise ValueError(f'recovery.route_turn_margin must be at least 1, got {self.route_turn_margin}')


class ObstacleMemory:
    """The obstacles the route search knows: those of the latest set, and those perception has let go.

    Kept by their stable ids, each with its latest outline, for `keep` seconds after its id
    last came. An id that leaves the set while one obstacle of the set, grown by `tolerance`,
    holds all its outline was refitted into that one (perception fits each scan afresh; half a
    search cell marks hardly a cell more) and is not kept; one judged moving is never kept, so
    a walker leaves no ghosts in the way.
    """

    def __init__(self, keep: float, tolerance: float):
        self.keep, self.tolerance = keep, tolerance
        self._kept: dict = {}           # id -> (obstacle, time its id last came)
        self._present: set = set()      # the ids of the latest set

    def reset(self) -> None:
        self._kept.clear()
        self._present = set()

    def __len__(self) -> int:
        return len(self._kept)

    def update(self, obstacles: Sequence[Obstacle], ids: Sequence, moving: Sequence[bool], t: float) -> list:
        """Take the set (`moving`: whether each is judged moving) at time t; return it and the let-go ones kept."""
        obstacles = list(obstacles)
        if self.keep <= 0:
            return obstacles
        present = set(ids)
        for i in self._present - present:
            if i in self._kept and _held(self._kept[i][0], obstacles, self.tolerance):
                del self._kept[i]
        for i, o, m in zip(ids, obstacles, moving):
            if m:
                self._kept.pop(i, None)
            else:
                self._kept[i] = (o, t)
        self._present = present
        for i in [i for i, (_, seen) in self._kept.items() if t - seen > self.keep]:
            del self._kept[i]
        return obstacles + [o for i, (o, _) in self._kept.items() if i not in present]


def _held(obstacle: Obstacle, obstacles: Sequence[Obstacle], tolerance: float) -> bool:
    """Whether one of `obstacles`, grown by `tolerance`, holds every vertex of `obstacle` (both convex: all of it)."""
    corners = getattr(obstacle, 'vertices', obstacle.centroid[None])
    return any(np.all(o.signed_distance(corners) <= tolerance) for o in obstacles
               if np.hypot(*(o.centroid - obstacle.centroid)) <= o.bounding_radius + tolerance)


@dataclass
class RecoveryStep:
    source: str       # reverse | route | unreachable
    plan: Plan


class Recovery:
    """The recovery state of one episode (one goal); `reset()` starts the next."""

    def __init__(self, params: RecoveryParams, vehicle: VehicleParams, turning_radius: float,
                 goal_decel: float, path_step: float, goal_tolerance: float):
        self.params, self.vehicle = params, vehicle
        self.turning_radius, self.goal_decel, self.path_step = turning_radius, goal_decel, path_step
        self.goal_tolerance = goal_tolerance
        self.deadlocks = 0              # deadlocks detected (all episodes)
        self.blocked_ways = 0           # routes taken round a blocked way (all episodes)
        self.reset()

    def reset(self) -> None:
        self.mode = NORMAL
        self.guiding = False            # the route is round a blocked way, not out of a deadlock
        self._best = math.inf           # nearest the car came to the goal since the last progress
        self._best_time = -math.inf
        self._stuck_distance = math.inf
        self._route: Optional[np.ndarray] = None
        self._route_time = -math.inf
        self._guide_time = -math.inf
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
            self.mode, self.guiding = NORMAL, False
            self._restart_watch(distance, t)
            return None
        elif self.mode == ROUTE and self._stuck(distance, t):
            self._deadlock(pose, goal, distance, obstacles, t)
        if self.mode == REVERSE:
            backed = float(np.dot(self._reverse_from[:2] - pose[:2],
                                  [np.cos(self._reverse_from[2]), np.sin(self._reverse_from[2])]))
            if backed >= self._next_look:
                # Far enough back once a route leaves the way the car faces, and the car can drive it.
                self._next_look = backed + p.route_look_spacing
                route = self._search(pose, goal, obstacles, forward_only=True, drivable=True)
                if route is not None:
                    self._follow(route, distance, t)
            # The way ends where the car is held (or reverse_distance); a controller that refuses
            # to back may not keep the car backing out for ever.
            end = min(p.reverse_distance, self._reverse_length - self.goal_tolerance) - self.path_step
            if self.mode == REVERSE and backed < end and not self._stuck(-backed, t):
                return RecoveryStep(REVERSE, self.reverse_plan(pose, self._reverse_length - backed, t))
            if self.mode == REVERSE:
                self._search_again(pose, goal, obstacles, distance, t)
        elif t - self._route_time >= p.route_replan_period and (
                self.mode == UNREACHABLE or self._blocked(obstacles) or self._off_route(pose)):
            self._search_again(pose, goal, obstacles, distance, t)
        if self.mode == UNREACHABLE:
            return RecoveryStep(UNREACHABLE, Plan.hold(pose, t))
        return RecoveryStep(ROUTE, self._route_plan(pose, t))

    def round_blocked(self, pose: np.ndarray, goal: np.ndarray, way: np.ndarray, obstacles: Sequence[Obstacle],
                      t: float) -> Optional[RecoveryStep]:
        """Return a route round what blocks `way` (poses (M, 3) to the goal) to follow at once, else None."""
        p = self.params
        if (not (p.enabled and p.route_round_blocked_goal) or self.mode != NORMAL
                or t - self._guide_time < p.route_replan_period or not self.blocks(way, obstacles)):
            return None
        self._guide_time = t
        route = self._search(pose, goal, obstacles, drivable=True)
        if route is None:
            return None
        self._stuck_distance = float(np.hypot(*(goal[:2] - pose[:2])))
        self._follow(route, self._stuck_distance, t)
        self.guiding = True
        self.blocked_ways += 1
        return RecoveryStep(ROUTE, self._route_plan(pose, t))

    def blocks(self, way: np.ndarray, obstacles: Sequence[Obstacle]) -> bool:
        """Whether the footprint along `way` (poses (M, 3)) comes within `route_clearance` of an obstacle."""
        return not _FootprintDiscs(self.vehicle, self.params.route_clearance, obstacles).clear(way)

    def release(self, pose: np.ndarray, goal: np.ndarray, t: float) -> None:
        """End a route round a blocked way: the planner has a usable target again."""
        if self.guiding:
            self.mode, self.guiding = NORMAL, False
            self._restart_watch(float(np.hypot(*(goal[:2] - pose[:2]))), t)

    def _deadlock(self, pose: np.ndarray, goal: np.ndarray, distance: float, obstacles, t: float) -> None:
        """Give the goal up when no route reaches it at all; else start backing out."""
        self.deadlocks += 1
        self.guiding = False
        self._stuck_distance = min(self._stuck_distance, distance) if self.mode == ROUTE else distance
        self._restart_watch(distance, t)
        if self._search(pose, goal, obstacles) is None:
            self.mode, self._route_time = UNREACHABLE, t
            return
        self._reverse_from, self._reverse_length = pose.copy(), self.clear_behind(pose, obstacles)
        self.mode, self._next_look = REVERSE, 0.0
        self._restart_watch(0.0, t)         # backing out, progress is the way backed

    def _search_again(self, pose, goal, obstacles, distance: float, t: float) -> None:
        # A route the car cannot join as it stands is still better than none: it leads away.
        route = self._search(pose, goal, obstacles, drivable=True)
        if route is None:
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

    def clear_behind(self, pose: np.ndarray, obstacles) -> float:
        """Return how far the car can back out along its axis, its footprint reverse_clearance clear (or no nearer).

        At most `reverse_distance` and the goal tolerance beyond, where the car is held.
        """
        p, veh = self.params, self.vehicle
        reach = p.reverse_distance + self.goal_tolerance
        back = -np.array([np.cos(pose[2]), np.sin(pose[2])])
        near = [o for o in obstacles
                if np.hypot(*(o.centroid - pose[:2])) - o.bounding_radius
                <= reach + veh.footprint_radius + p.reverse_clearance]
        # A car stuck nearer than reverse_clearance (drift, a lagging brake) may still back away:
        # the way back must only never come nearer than where it stands.
        needed = min(p.reverse_clearance, clearance(veh.footprint(*pose), near)) if near else 0.0
        clear = 0.0
        for s in np.arange(self.path_step, reach + 1e-9, self.path_step):
            x, y = pose[:2] + s * back
            if near and clearance(veh.footprint(x, y, pose[2]), near) < needed:
                break
            clear = s
        return clear

    def reverse_plan(self, pose: np.ndarray, length: float, t: float) -> Plan:
        s = np.arange(0.0, length + 1e-9, self.path_step)
        back = -np.array([np.cos(pose[2]), np.sin(pose[2])])
        poses = np.column_stack([pose[0] + s * back[0], pose[1] + s * back[1], np.full(len(s), pose[2])])
        speed = min(self.params.reverse_speed, abs(self.vehicle.min_speed))
        return Plan.along(poses, s, speed, self.goal_decel, t0=t, reverse=True)

    # --- the route --------------------------------------------------------------------------

    def _search(self, pose: np.ndarray, goal: np.ndarray, obstacles,
                forward_only: bool = False, drivable: bool = False) -> Optional[np.ndarray]:
        """Return the smoothed route from the car to the goal, or None when no search finds one.

        The search tries the way the car faces with the clearance; then (not `forward_only`) any
        way with it, then as tight as the car itself. A `drivable` route is redrawn as the car
        can drive it (None where it cannot).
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
                route = smooth_path(points, search.smoothing_window, self.path_step)
                if not drivable:
                    return route
                # A hop may swing a turning radius wider than the grid it redraws.
                return self._drivable(pose, route, obstacles, bounds + self.turning_radius * np.array([-1, -1, 1, 1]))
        return None

    def _drivable(self, pose: np.ndarray, route: np.ndarray, obstacles, bounds: np.ndarray) -> Optional[np.ndarray]:
        """Return the route redrawn as Dubins hops the car can drive from its pose, or None.

        Each hop is a clear Dubins path to a point of the route within `route_join_distance`
        (with the route's heading there), the one that leaves the shortest way to the end; only
        the first hop, which may have to turn the car round, may be longer than `route_detour`
        times the stretch of route it replaces. No hop turns back on itself by more than
        LOOP_TURN: where only a loop joins the route, the car must back out further (a loop
        drawn from too near a turn of the route took the car once round a 33 m circle and
        out of its time, docs/benchmarks.md). Every pose stays in `bounds`.
        """
        p = self.params
        step = np.diff(route, axis=0)
        heading = np.append(np.arctan2(step[:, 1], step[:, 0]), np.arctan2(step[-1, 1], step[-1, 0]))
        along = np.concatenate([[0.0], np.cumsum(np.hypot(step[:, 0], step[:, 1]))])
        spacing = max(1, round(p.route_look_spacing / self.path_step))
        radius = self.turning_radius * p.route_turn_margin
        footprint = _FootprintDiscs(self.vehicle, p.route_clearance, obstacles)
        hops, here, i = [], np.asarray(pose, dtype=float), 0
        while i < len(route) - 1:
            joins = np.flatnonzero((along > along[i]) & (along <= along[i] + p.route_join_distance))[::-spacing]
            # The hop that makes the whole way shortest first; after the first, no long detours.
            candidates = sorted(((path.length + along[-1] - along[j], -j, j, path) for j in joins
                                 for path in self._hops(here, route, heading, j, radius)
                                 if path.turning_back <= LOOP_TURN
                                 and (not hops or path.length <= p.route_detour * (along[j] - along[i]))),
                                key=lambda c: c[:2])
            hop = None
            for _, _, j, path in candidates:
                poses, _ = path.sample(self.path_step)
                if _inside(poses, bounds) and footprint.clear(poses):
                    hop = poses
                    break
            if hop is None:
                return None
            hops.append(hop[:-1, :2])
            here, i = hop[-1], j
        # Hops end between samples: evenly spaced again, the headings drawn from the points hold.
        return resample_path(np.vstack(hops + [route[-1:]]), self.path_step)

    @staticmethod
    def _hops(here: np.ndarray, route: np.ndarray, heading: np.ndarray, j: int, radius: float) -> list:
        """Return the Dubins paths from `here` onto the route's point j: at its end, any heading will do."""
        if j == len(route) - 1:
            path = turn_and_straight(here, route[j], radius)
            return [path] if path is not None else []
        return candidate_paths(here, [*route[j], heading[j]], radius)

    def _blocked(self, obstacles) -> bool:
        """Whether an obstacle now lies on the route (within half the car's width of it)."""
        half = self.vehicle.width / 2
        # Only an obstacle whose bounding circle comes within reach needs its exact distance.
        return any(np.any(o.signed_distance(self._route) < half) for o in obstacles
                   if np.min(np.hypot(*(self._route - o.centroid).T)) - o.bounding_radius < half)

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


class _FootprintDiscs:
    """The car's footprint as discs along its axis, each kept `clearance` from the obstacles.

    Discs make the check of a whole path a few vectorised distance calls; they cover the true
    rectangle (and a little more at its sides).
    """

    def __init__(self, vehicle: VehicleParams, clearance: float, obstacles):
        count = max(1, math.ceil(vehicle.length / vehicle.width))
        spacing = vehicle.length / count
        self.offsets = vehicle.centre_offset + spacing * (np.arange(count) - (count - 1) / 2)
        self.needed = math.hypot(spacing / 2, vehicle.width / 2) + clearance
        self.obstacles = list(obstacles)
        self.centroids = np.array([o.centroid for o in self.obstacles]).reshape(-1, 2)
        self.radii = np.array([o.bounding_radius for o in self.obstacles])

    def clear(self, poses: np.ndarray) -> bool:
        """Whether every disc of the footprint at every pose (M, 3) keeps its clearance."""
        heading = np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], axis=1)
        centres = (poses[:, None, :2] + self.offsets[None, :, None] * heading[:, None, :]).reshape(-1, 2)
        # Only an obstacle whose bounding circle comes within reach needs its exact distance.
        low, high = centres.min(axis=0), centres.max(axis=0)
        gap = np.hypot(*np.maximum(np.maximum(low - self.centroids, self.centroids - high), 0.0).T) - self.radii
        return all(np.min(self.obstacles[k].signed_distance(centres)) >= self.needed
                   for k in np.flatnonzero(gap < self.needed))


def _inside(poses: np.ndarray, bounds: np.ndarray) -> bool:
    return bool(np.all((poses[:, :2] >= bounds[:2]) & (poses[:, :2] <= bounds[2:])))
