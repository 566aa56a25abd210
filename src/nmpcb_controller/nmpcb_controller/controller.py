"""The MPC controller around the OCP: obstacles in, one safe command out, every step.

Pure Python + numpy + CasADi; no ROS. Each step predicts the measured state to the time the
command takes effect, picks the obstacles in range, builds the slot halfspaces and distances,
warm-starts from the shifted previous solution and solves.

Safety does not rest on the solver. A solve is used only if its plan keeps the true footprint off
every obstacle *and* it leaves a certified stop: the plan's first steps (at most fallback_steps)
followed by full braking with the steering held, checked to standstill against the true
footprint. That stop is kept; a failed, late, non-finite or unsafe solve makes the car follow it,
after checking it again from the state the car is really in (else braking with a steering that
the check finds clear). By induction the car always holds a checked way to stop, however many
solves in a row are lost. Every fallback is counted by reason.

Obstacles that move (an `ObstacleMotion`: velocities from perception's `obstacles/tracks`) are
predicted at constant velocity: the OCP's halfspaces of a moving obstacle are translated along
the horizon step by step, grown by its velocity's uncertainty, and every check (plan, certified
stop, last command) takes each pose against the obstacles where they will be at that pose's time.
"""
from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np

from nmpcb_common.geometry import ConvexPolygon, wrap_angle
from nmpcb_common.obstacles import ObstacleSet, PackedPolygons
from nmpcb_common.tracks_cdr import ObstacleTracks
from nmpcb_common.vehicle import SETTLED, VehicleParams, lag_closes, lag_speed, stopping_distance, stopping_time
from nmpcb_controller.ocp import (
    FEASIBLE_STATUS,
    PAD_OFFSET,
    MpcParams,
    MpcProblem,
    Solution,
    effective_inclusion_radius,
    stop_reach,
)

# Plans are checked against contact with a little slack for the solver's own tolerance.
PLAN_CHECK_SLACK = 1e-3
# Integration step of the state prediction over the commands in flight [s].
PREDICTION_STEP = 0.01


@dataclass
class ControlOutput:
    accel: float
    steer: float
    speed: float                 # commanded speed v + a dt (what cmd_vel's linear.x carries)
    yaw_rate: float              # speed tan(steer) / L (cmd_vel's angular.z)
    horizon: np.ndarray          # (N+1, 4) predicted [x, y, v, theta]
    status: str
    solve_time: float            # seconds in the solver this step (0 when none ran)
    iterations: int
    fallback: bool
    reason: str                  # '' when the solve was used
    obstacles: int               # obstacles in the OCP this step


def footprint_corners(vehicle: VehicleParams, states: np.ndarray) -> np.ndarray:
    """Corners (T, 4, 2) of the car's true rectangle for states (T, >=4), counter-clockwise."""
    heading = np.stack([np.cos(states[:, 3]), np.sin(states[:, 3])], axis=-1)[:, None, :]
    left = np.stack([-heading[..., 1], heading[..., 0]], axis=-1)
    along = np.array([vehicle.length - vehicle.rear_overhang, -vehicle.rear_overhang,
                      -vehicle.rear_overhang, vehicle.length - vehicle.rear_overhang])[None, :, None]
    across = (vehicle.width / 2 * np.array([1, 1, -1, -1]))[None, :, None]
    return states[:, None, :2] + along * heading + across * left


def clear_of(vehicle: VehicleParams, states: np.ndarray, packed: 'PackedPolygons', subset: np.ndarray,
             margin=PLAN_CHECK_SLACK) -> bool:
    """Whether the true footprint at every state (T, >=4) keeps `margin` from the polygons.

    The polygons are those of `packed` indexed by `subset`; `margin` is one for all states or
    one per state (T,).
    """
    if not len(states) or not len(subset):
        return True
    return not packed.touches(footprint_corners(vehicle, np.asarray(states)), subset, margin).any()


def _along_arc(state: np.ndarray, steer: float, wheelbase: float, s: np.ndarray):
    """(x, y, theta) after signed travel s of the rear axle with the steering held.

    The path is a circular arc (a line for zero steering), in closed form.
    """
    x, y, _, theta = (float(c) for c in state[:4])
    half = s * math.tan(steer) / wheelbase / 2               # half the heading change
    chord = s * np.sinc(half / np.pi)                        # 2 sin(half) / curvature, stable at 0
    return x + chord * np.cos(theta + half), y + chord * np.sin(theta + half), theta + 2 * half


def arc_times(vehicle: VehicleParams, start_speed: float, arc: np.ndarray, lag: float = 0.0) -> np.ndarray:
    """Return the seconds (T,) from the start of a `stopping_arc` to each of its states (see `stopping_distance`)."""
    speeds = np.abs(arc[:, 2])
    times = (abs(start_speed) - speeds) / vehicle.max_accel
    slow = lag_speed(start_speed, vehicle.max_accel, lag)
    if slow > 0:
        behind = lag * np.log(slow / np.maximum(speeds, SETTLED * slow))
        times = np.where(speeds < slow, (abs(start_speed) - slow) / vehicle.max_accel + behind, times)
    return times


def stopping_arc(vehicle: VehicleParams, state: np.ndarray, steer: float, spacing: float,
                 lag: float = 0.0) -> np.ndarray:
    """States (T, 4) of a stop at full braking with the steering held, behind the speed lag `lag` [s].

    They run from `state` (excluded) to standstill, every `spacing` metres of travel. Closed
    form: with the steering held the bicycle's rear axle runs on a circle (a line for zero
    steering), whatever the speed; the speeds are `stopping_distance`'s.
    """
    v = float(state[2])
    a = vehicle.max_accel
    distance = stopping_distance(v, a, lag)
    travel = np.linspace(0.0, distance, max(1, math.ceil(distance / spacing)) + 1)[1:]
    slow = lag_speed(v, a, lag)
    limited = (v * v - slow * slow) / (2 * a)            # the travel at the limit
    speed = np.sqrt(np.maximum(v * v - 2 * a * np.minimum(travel, limited), 0.0))
    if slow > 0:
        speed = np.where(travel > limited, np.maximum(slow - (travel - limited) / lag, 0.0), speed)
    x, y, theta = _along_arc(state, steer, vehicle.wheelbase, math.copysign(1.0, v) * travel)
    return np.column_stack([x, y, math.copysign(1.0, v) * speed, theta])


def braking_input(vehicle: VehicleParams, speed: float, dt: float) -> float:
    """Return the acceleration that brakes towards standstill within the limit, stopping exactly."""
    return float(np.clip(-speed / dt, -vehicle.max_accel, vehicle.max_accel))


def rollout(vehicle: VehicleParams, state: np.ndarray, inputs: np.ndarray, steps: int, steer_hold: float,
            dt: float) -> np.ndarray:
    """States (steps+1, 4) of the prediction model under `inputs` (a, delta), then braking.

    The braking holds `steer_hold` for the remaining steps.
    """
    states = np.empty((steps + 1, 4))
    states[0] = state[:4]
    for k in range(steps):
        x, y, v, theta = states[k]
        a, delta = inputs[k] if k < len(inputs) else (braking_input(vehicle, v, dt), steer_hold)
        states[k + 1] = (x + v * math.cos(theta) * dt, y + v * math.sin(theta) * dt, v + a * dt,
                         theta + v * math.tan(delta) / vehicle.wheelbase * dt)
    return states


def predict_state(vehicle: VehicleParams, state: np.ndarray, start: float, end: float,
                  commands: Sequence[Tuple[float, float, float]], lag: float = 0.0) -> np.ndarray:
    """Return the state at `end` from one measured at `start`, driven by the commands in flight.

    Each command is (time it took effect, speed, steer): the driver tracks the speed within the
    acceleration limit, behind a first-order lag of `lag` seconds where it has one, and sets the
    steering (the contract of cmd_vel).
    """
    x, y, v, theta = (float(c) for c in state[:4])
    t = start
    while t < end - 1e-9:
        active = [c for c in commands if c[0] <= t + 1e-9]
        target, steer = (active[-1][1], active[-1][2]) if active else (v, 0.0)
        upcoming = [c[0] for c in commands if c[0] > t + 1e-9]
        h = min(PREDICTION_STEP, end - t, (upcoming[0] - t) if upcoming else math.inf)
        dv = float(np.clip((target - v) * lag_closes(h, lag), -vehicle.max_accel * h, vehicle.max_accel * h))
        mean_v = v + dv / 2
        x, y = x + mean_v * math.cos(theta) * h, y + mean_v * math.sin(theta) * h
        theta += mean_v * math.tan(steer) / vehicle.wheelbase * h
        v += dv
        t += h
    return np.array([x, y, v, theta])


def last_command_stop(vehicle: VehicleParams, state: np.ndarray, speed: float, steer: float, hold: float,
                      spacing: float, lag: float = 0.0) -> Tuple[np.ndarray, np.ndarray]:
    """States (T, 4) of the car if the command (speed, steer) is the last it gets, and their times (T,).

    The car tracks the speed within the acceleration limit (behind the speed lag `lag` [s] once
    that is the slower) for `hold` seconds (the driver's watchdog), then brakes fully with the
    steering held, to standstill; the times are seconds from `state`.
    """
    v0 = float(state[2])
    accel = math.copysign(vehicle.max_accel, speed - v0)
    # s at the limit: until the speed is tracked, or behind a lag until the lag is the slower.
    reached = min(hold, max(abs(speed - v0) - lag * vehicle.max_accel, 0.0) / vehicle.max_accel)
    v_end = v0 + accel * reached
    v_hold = v_end + (speed - v_end) * lag_closes(hold - reached, lag) if lag > 0 else v_end
    top = max(abs(v0), abs(v_hold))
    t = np.linspace(0.0, hold, max(1, math.ceil(top * hold / spacing)) + 1)[1:] if hold > 0 else np.zeros(0)
    ramp = np.minimum(t, reached)
    if lag > 0:
        closed = -np.expm1(-(t - ramp) / lag)            # the share of the gap to the setpoint closed
        speeds = v0 + accel * ramp + (speed - v_end) * closed
        s = v0 * ramp + accel * ramp ** 2 / 2 + speed * (t - ramp) - (speed - v_end) * lag * closed
    else:
        speeds = v0 + accel * ramp
        s = v0 * ramp + accel * ramp ** 2 / 2 + v_end * (t - ramp)
    x, y, theta = _along_arc(state, steer, vehicle.wheelbase, s)
    held = np.column_stack([x, y, speeds, theta])
    end = held[-1] if len(held) else np.asarray(state[:4], dtype=float)
    arc = stopping_arc(vehicle, end, steer, spacing, lag)
    return np.vstack([held, arc]), np.concatenate([t, (t[-1] if len(t) else 0.0)
                                                   + arc_times(vehicle, end[2], arc, lag)])


@dataclass(frozen=True)
class ObstacleMotion:
    """How the obstacles of one step move, as estimated at `time` (their scan's stamp) [s].

    `velocities` (n, 2) [m/s] and `spreads` (n,) [m/s], the standard deviation of each speed
    estimate, line up with the obstacles; a static obstacle has zero velocity and spread.
    `objects` (n,), where given, numbers the object each obstacle is a piece of (-1: none).
    """

    velocities: np.ndarray
    spreads: np.ndarray
    time: float
    objects: Optional[np.ndarray] = None

    @staticmethod
    def of_tracks(tracks: ObstacleTracks, ids: Sequence, time: float) -> 'ObstacleMotion':
        """Return the motion of obstacles `ids` (marker ids) from perception's tracks.

        Only a track judged moving gives its obstacle a velocity: a static object's estimate is
        noise about zero. The spread is the square root of the velocity covariance's largest
        eigenvalue (the worst direction). The pieces of one object are the rows with the same
        values (the contract: they share their object's).
        """
        moving = np.asarray(tracks.moving, dtype=bool)
        row = {int(i): k for k, i in enumerate(np.asarray(tracks.ids)[moving])}
        velocities = np.asarray(tracks.velocities, dtype=float)[moving]
        spreads = np.sqrt(np.maximum(np.linalg.eigvalsh(np.asarray(tracks.covariances, dtype=float)[moving])
                                     [:, -1], 0.0)) if moving.any() else np.zeros(0)
        values = np.column_stack([np.asarray(tracks.positions, dtype=float)[moving], velocities, spreads])
        object_of = np.unique(values, axis=0, return_inverse=True)[1].ravel() if len(values) else np.zeros(0, int)
        found = [row.get(int(i), -1) for i in ids]
        return ObstacleMotion(np.array([velocities[k] if k >= 0 else (0.0, 0.0) for k in found]).reshape(-1, 2),
                              np.array([spreads[k] if k >= 0 else 0.0 for k in found]), time,
                              np.array([object_of[k] if k >= 0 else -1 for k in found], dtype=int))


@dataclass(frozen=True)
class CertifiedStop:
    """A way to standstill checked against the true footprint.

    From `start`, the plan's `inputs` one per dt, then full braking with `steer_hold`.
    """

    start: float
    inputs: np.ndarray        # (j, 2) [a, delta], j >= 1
    steer_hold: float


class MpcController:
    """`step(state, reference, obstacles, now)` -> ControlOutput.

    state [x, y, v, theta] of the rear-axle centre, reference (N+1, 4) [x, y, v, theta] at
    now + k dt (see Plan.sample), obstacles a sequence of ConvexPolygon / Circle (ids: stable
    keys for them, so that their dual variables carry over between steps; default: the objects'
    identities), now in seconds; `motion` (an ObstacleMotion) says how they move (default: all
    static).
    """

    def __init__(self, params: MpcParams, vehicle: VehicleParams):
        self.params = params
        self.vehicle = vehicle
        # The car's speed lag [s]: every prediction and stop follows it, and setpoints lead by it.
        self.lag = params.speed_time_constant
        self.problems = [MpcProblem(params, vehicle, k) for k in range(params.max_obstacles + 1)]
        self.cover = self.problems[0].cover
        self.inclusion_radius = effective_inclusion_radius(params, vehicle)
        # Plans and stops are checked against every obstacle they can reach, in the OCP or not.
        self.check_radius = max(self.inclusion_radius, stop_reach(params, vehicle))
        # The farthest ahead any checked pose lies [s]: the horizon, or the last command held
        # and a stop from top speed. A moving obstacle comes this much nearer meanwhile.
        self.prediction_time = max(params.horizon * params.dt, params.driver_timeout
                                   + stopping_time(vehicle.max_speed, vehicle.max_accel, self.lag)
                                   + params.prediction_stand_time)
        # The times after a stop's end at which the standing car is checked against moving obstacles.
        self._stand_times = params.dt * np.arange(1, math.ceil(params.prediction_stand_time / params.dt - 1e-9) + 1)
        self._plan_times = params.dt * np.arange(1, params.horizon + 1)
        self.fallbacks: Counter = Counter()
        self.solve_failures: Counter = Counter()
        self.accepted_unconverged = 0      # solves used as feasible though not converged
        # Solves used although a moving obstacle left no stop clear, not even braking at once.
        self.stops_past_moving = 0
        self._obstacles = ObstacleSet(params.circle_sides)
        self._packed = self._obstacles.packed
        self._still(0)
        self.reset()

    def _still(self, n: int) -> None:
        """Take the n obstacles of this step as static."""
        self._velocity, self._spread = np.zeros((n, 2)), np.zeros(n)
        self._moving = np.zeros(n, dtype=bool)
        self._age = 0.0

    def reset(self) -> None:
        self._last: Optional[Solution] = None       # latest converged solution: the warm start
        self._last_time = -math.inf
        self._slot_ids: List[object] = []
        self._slot_facets: List[np.ndarray] = []
        self._previous_input = np.zeros(2)
        self._stop: Optional[CertifiedStop] = None
        self._gap_held = math.inf
        # (time it takes effect, speed, steer) of the latest commands, for the state prediction.
        self._commands: deque = deque(maxlen=4)

    def warm_up(self) -> None:
        """Step every problem once, past as many obstacles as it has slots, then forget those steps.

        A problem's first solve allocates the solver's workspace (1.2 to 2.3 MB of resident
        memory per slot count, measured): warmed up, a node's memory is flat from its first step
        instead of stepping up minutes into a run, when a slot count is first met. The counters
        and the warm start are as they were.
        """
        counters = (Counter(self.fallbacks), Counter(self.solve_failures), self.accepted_unconverged,
                    self.stops_past_moving)
        p, veh = self.params, self.vehicle
        speed = veh.max_speed / 2
        travel = speed * p.dt * np.arange(p.horizon + 1)
        reference = np.column_stack([travel, np.zeros_like(travel), np.full_like(travel, speed), np.zeros_like(travel)])
        # Squares on both sides of the straight drive, alternately, all well within the inclusion radius.
        side = veh.width / 2
        obstacles = [ConvexPolygon.rectangle(self.inclusion_radius * (0.25 + 0.5 * j / max(p.max_obstacles, 1)),
                                             (-1) ** j * 1.5 * veh.width, side, side) for j in range(p.max_obstacles)]
        for slots in range(len(self.problems)):
            self.reset()
            self.step(np.array([0.0, 0.0, speed, 0.0]), reference, obstacles[:slots], now=0.0)
        self.fallbacks, self.solve_failures, self.accepted_unconverged, self.stops_past_moving = counters
        self.reset()

    # --- obstacles ----------------------------------------------------------------------

    def _pack(self, obstacles, ids, motion: Optional['ObstacleMotion'] = None,
              now: float = 0.0) -> Tuple[PackedPolygons, list]:
        """Pack the obstacles, each moved on to where it is predicted `now`, and keep their motion.

        The pieces of one moving object become their convex hull, one obstacle (keyed by its
        first piece's id): perception cuts a walker into several, which would fill the OCP's
        slots, leaving out pieces that every plan is checked against. Returns the packed
        polygons and their keys.
        """
        self._still(len(obstacles))
        if motion is not None and self.params.predict_obstacles:
            velocity = np.asarray(motion.velocities, dtype=float).reshape(len(obstacles), 2)
            spread = np.asarray(motion.spreads, dtype=float).reshape(len(obstacles))
            moving = np.any(velocity != 0, axis=1)
            if moving.any():
                obstacles, ids, keep = self._merged(obstacles, ids, moving, motion.objects)
                velocity, spread, moving = velocity[keep], spread[keep], moving[keep]
                # A stamp from another clock (or the future) must not throw the obstacles far off.
                self._age = min(max(now - motion.time, 0.0), self.prediction_time)
                obstacles = [o.translated(v * self._age) if m else o for o, v, m in zip(obstacles, velocity, moving)]
            self._velocity, self._spread, self._moving = velocity, spread, moving
        self._packed = self._obstacles.update(obstacles, ids)
        return self._packed, ids

    def _merged(self, obstacles, ids, moving: np.ndarray, objects: Optional[np.ndarray]):
        """Return the obstacles and keys with each moving object's pieces as one hull, and which rows stand for them."""
        if objects is None:
            return obstacles, ids, np.arange(len(obstacles))
        obstacles, ids = list(obstacles), list(ids)
        keep = []
        for i in range(len(obstacles)):
            pieces = np.flatnonzero(moving & (objects == objects[i])) if moving[i] and objects[i] >= 0 else [i]
            if pieces[0] != i:
                continue            # a later piece of an object already merged
            if len(pieces) > 1:
                points = np.vstack([obstacles[k].as_polygon(self.params.circle_sides).vertices for k in pieces])
                obstacles[i] = ConvexPolygon.from_points(points)
            keep.append(i)
        return [obstacles[k] for k in keep], [ids[k] for k in keep], np.array(keep, dtype=int)

    def _growth(self, spread, times: np.ndarray) -> np.ndarray:
        """Return how much a moving obstacle's margin has grown (T,) at `times` from now: its speed's uncertainty."""
        p = self.params
        return np.minimum(p.prediction_margin_gain * spread * (self._age + np.asarray(times)), p.prediction_margin_cap)

    def _in_range(self, centres, packed: PackedPolygons, ids, ahead=None) -> Tuple[List[tuple], np.ndarray]:
        """Every obstacle within the inclusion radius, most relevant first, and those within reach of a stop.

        The first is a list of (distance, key, polygon, disc distances, index) of every obstacle within
        the inclusion radius of the car's cover discs `centres`, the most relevant first; the
        second the indices of the polygons within reach of a stop, which every plan and stop is
        checked against.

        Relevance is the nearest approach of the discs along `ahead` (disc centres over the
        expected horizon; default: where the car is): when there are more obstacles in range
        than slots, the ones the plan drives towards enter the OCP, not the ones beside or
        behind the car (perception splits one object into several polygons, which would
        otherwise fill the slots).
        """
        if not len(packed):
            return [], np.zeros(0, dtype=int)
        disc = packed.signed_distance(centres)                          # (n, D)
        gap = disc.min(axis=1) - self.cover.radius
        # A moving obstacle may come nearer by as much as it walks while any checked pose lies ahead.
        reach = gap if not self._moving.any() else \
            gap - np.hypot(*self._velocity.T) * self.prediction_time - self._growth(self._spread, 0.0) * self._moving
        near = np.flatnonzero(reach <= self.inclusion_radius)
        checked = np.flatnonzero(reach <= self.check_radius)
        rank = gap if ahead is None or not len(near) else np.full(len(gap), np.inf)
        if ahead is not None and len(near):
            rank[near] = packed.signed_distance(ahead.reshape(-1, 2), near).min(axis=1)
            steps = self.params.dt * np.arange(len(ahead))
            for i in near[self._moving[near]]:
                # Nearness to where it will be at each step: the discs moved back by its travel.
                relative = ahead - (steps[:, None] * self._velocity[i])[:, None, :]
                rank[i] = packed.signed_distance(relative.reshape(-1, 2), np.array([i])).min()
        return [(gap[i], ids[i], packed.polygons[i], disc[i], i)
                for i in near[np.argsort(rank[near], kind='stable')]], checked

    def _facets(self, poly: ConvexPolygon, points: np.ndarray) -> np.ndarray:
        """Return the indices (ascending) of the facets that face `points` most; all when they fit."""
        S = self.params.facets_per_obstacle
        n = len(poly.b)
        if n <= S:
            return np.arange(n)
        score = (points @ poly.A.T - poly.b).max(axis=0)
        return np.sort(np.argsort(-score)[:S])

    def _hold_gap(self, state: np.ndarray, checked: np.ndarray) -> None:
        """Set the most the stops keep this step: the gap the car has now.

        A car inside a stop's margin (an obstacle seen nearer than before, a stop that ran long)
        has no stop that keeps it, and braking alone would hold it there for good; its stops
        keep the gap it has instead, so it never comes nearer while the OCP takes it out.
        """
        gap = math.inf
        if len(checked):
            gap = self._packed.gaps(footprint_corners(self.vehicle, state[None]), checked).min()
        self._gap_held = max(float(gap) - PLAN_CHECK_SLACK, 0.0)

    def _stop_margin(self, speed: float) -> float:
        """Return the clearance a stop that starts at `speed` keeps: stop_margin and stop_headway of travel.

        The model brakes at once and at the limit; a real driver's latency and its speed loop's
        lag make a stop run on by a distance that grows with the speed (docs/controller.md). A
        stop keeps no more than the OCP's own margin, which its plans keep while driving, nor
        more than the gap the car has.
        """
        p = self.params
        grown = min(p.stop_margin + p.stop_headway * abs(speed), max(p.stop_margin, p.clearance_margin))
        return min(grown, self._gap_held)

    def _slot_sets(self, state: np.ndarray, A: np.ndarray, b: np.ndarray,
                   polygons: Sequence[ConvexPolygon]) -> List[ConvexPolygon]:
        """Return what each slot's halfspaces A (K, S, 2), b (K, S) keep the car out of, near it.

        That is the kept facets' intersection, larger than the slot's polygon and possibly
        unbounded: it is cut to a square around the car that holds its points within reach
        (the slot's polygon lies within reach).
        """
        reach = self.check_radius + self.vehicle.length
        square = ConvexPolygon.rectangle(state[0], state[1], 2 * reach, 2 * reach)
        return [square.clipped(A[s], b[s]) or polygons[s] for s in range(len(polygons))]

    # --- the step -----------------------------------------------------------------------

    def step(self, state, reference, obstacles: Sequence, now: float, ids: Optional[Sequence] = None,
             state_time: Optional[float] = None, deadline: Optional[float] = None,
             motion: Optional[ObstacleMotion] = None) -> ControlOutput:
        """Compute one step's ControlOutput.

        `now`: when the command takes effect (the reference starts there); `state_time`: when
        the state was measured (default `now`), the state is predicted to `now` over the commands
        in flight; `deadline`: this step's solve budget in seconds (default params.deadline);
        `motion`: the obstacles' velocities (default, or with predict_obstacles false: static).
        """
        p, veh = self.params, self.vehicle
        state = np.asarray(state, dtype=float).reshape(4)
        reference = np.asarray(reference, dtype=float).reshape(p.horizon + 1, 4)
        ids = [id(o) for o in obstacles] if ids is None else list(ids)
        if not (np.all(np.isfinite(state)) and np.all(np.isfinite(reference)) and math.isfinite(now)):
            packed, ids = self._pack(obstacles, ids, motion, now if math.isfinite(now) else 0.0)
            checked = self._in_range(self.cover.centres(np.nan_to_num(state)), packed, ids)[1]
            self._hold_gap(np.nan_to_num(state), checked)
            return self._fallback(np.nan_to_num(state), now, 'nan_input', checked, allow_plan=False)
        if state_time is not None and state_time < now:
            state = predict_state(veh, state, state_time, now, self._commands, self.lag)
        reference = reference.copy()
        # Headings of the reference taken near the car's own, so that the cost sees the short way.
        reference[:, 3] = state[3] + np.unwrap(wrap_angle(reference[:, 3] - state[3]))

        guess = self._guess(state, reference, now)
        ahead = self.cover.centres(guess)                               # (N+1, D, 2)
        packed, ids = self._pack(obstacles, ids, motion, now)
        nearby, checked = self._in_range(self.cover.centres(state), packed, ids, ahead=ahead)
        self._hold_gap(state, checked)
        in_range = nearby[:p.max_obstacles]
        problem = self.problems[len(in_range)]
        # Slots keep the obstacles they held, so that the warm start follows each obstacle.
        previous = {key: s for s, key in enumerate(self._slot_ids)}
        ordered = sorted(in_range, key=lambda item: previous.get(item[1], len(previous) + item[0]))
        K, S, Nc = problem.K, problem.S, p.cbf_horizon
        A = np.zeros((K, S, 2))
        b = np.full((K, Nc + 1, S), PAD_OFFSET)
        slot_source = np.full(K, -1)
        facet_source = np.full((K, S), -1)
        facets_now = []
        times = p.dt * np.arange(Nc + 1)
        look = ahead[1:Nc + 1].reshape(-1, 2)
        for s, (_, key, poly, _, i) in enumerate(ordered):
            if not self._moving[i]:
                facets = self._facets(poly, look)
                b[s, :, :len(facets)] = poly.b[facets]
            else:
                # Where it will be at each step, grown by its velocity's uncertainty; the facets
                # kept are those facing the discs relative to it.
                travel = times[:, None] * self._velocity[i]                          # (Nc + 1, 2)
                facets = self._facets(poly, (ahead[1:Nc + 1] - travel[1:, None, :]).reshape(-1, 2))
                b[s, :, :len(facets)] = poly.b[facets] + travel @ poly.A[facets].T + \
                    self._growth(self._spread[i], times)[:, None]
            facets_now.append(facets)
            A[s, :len(facets)] = poly.A[facets]
            t = previous.get(key, -1)
            if t >= 0 and self._last is not None:
                slot_source[s] = t
                old = self._slot_facets[t]
                position = {f: i for i, f in enumerate(old)}
                facet_source[s, :len(facets)] = [position.get(f, -1) for f in facets]
        disc = np.array([d for _, _, _, d, _ in ordered]).reshape(-1, len(self.cover.offsets))
        polygons = [poly for _, _, poly, _, _ in ordered]
        block = problem.block
        reach = block.reach_bound(state, A, b[:, 0])
        near = np.flatnonzero((reach < block.margins).any(axis=1))
        if len(near):
            reach[near] = block.reach(state, self._slot_sets(state, A[near], b[near, 0], [polygons[s] for s in near]))
        h, m = block.decay_start(block.distances(state, polygons, disc), reach)
        fresh = self._plan_age(now) is not None
        if not fresh and p.solver != 'ipopt_default':
            # A cold start where the car is, braking: the reference's poses lie where it is not
            # (after a run of lost solves, often far ahead of a car that stands), and from there
            # the solver ran out of iterations on states that standing still already solves.
            guess = rollout(veh, state, np.zeros((0, 2)), p.horizon, float(self._previous_input[1]), p.dt)
        warm = problem.warm_start(state, self._previous_input, guess, A, b, self._last if fresh else None,
                                  slot_source, facet_source)
        try:
            sol = problem.solve(state, self._previous_input, reference, A, b, h, m, warm)
        except RuntimeError as err:   # CasADi raises on evaluation errors; never let it escape
            self.solve_failures['exception'] += 1
            return self._fallback(state, now, 'solver_exception', checked,
                                  status=str(err).splitlines()[-1][:80])
        reason = self._rejection(sol, p.deadline if deadline is None else deadline)
        stop = None
        if not reason:
            reason, stop = self._safety(sol, state, checked, now)
        if sol.success and reason != 'nan_solution':
            # A converged solve seeds the next one even when it is not used (late, or unsafe to
            # drive): else, after a few lost solves, every solve starts cold, takes longer, and
            # is lost too, and the car stays braked.
            self._last, self._last_time = sol, now
            self._slot_ids = [key for _, key, _, _, _ in ordered]
            self._slot_facets = facets_now
        if reason:
            self.solve_failures[reason] += 1
            return self._fallback(state, now, reason, checked, status=sol.status, solve_time=sol.solve_time,
                                  iterations=sol.iterations, obstacles=K)
        self._stop = stop
        self.accepted_unconverged += sol.status.startswith(FEASIBLE_STATUS)
        return self._command(sol.inputs[0], state, sol.states, sol.status, sol.solve_time,
                             sol.iterations, '', K, now)

    def _guess(self, state, reference, now) -> np.ndarray:
        """States (N+1, 4) the solution is expected near.

        The previous plan moved on, else the reference.
        """
        age = self._plan_age(now)
        if age is None or self.params.solver == 'ipopt_default':
            guess = reference.copy()
        else:
            plan = self._last.states
            guess = plan[np.minimum(np.arange(len(plan)) + age, len(plan) - 1)].copy()
        guess[0] = state
        return guess

    def _plan_age(self, now) -> Optional[int]:
        """Return the steps since the last accepted plan, or None when there is none fresh enough."""
        if self._last is None:
            return None
        age = int(round((now - self._last_time) / self.params.dt))
        return age if 0 <= age <= self.params.fallback_steps else None

    def _rejection(self, sol: Solution, deadline: float) -> str:
        if not (np.all(np.isfinite(sol.states)) and np.all(np.isfinite(sol.inputs))):
            return 'nan_solution'
        if sol.solve_time > deadline:
            return 'late'
        if not sol.success:
            return 'solver_failed'
        return ''

    def _safety(self, sol: Solution, state: np.ndarray, checked: np.ndarray,
                now: float) -> Tuple[str, Optional[CertifiedStop]]:
        """('', the longest certified stop) when the plan is safe to drive, else (why not, None).

        The plan's true rectangles must not touch any obstacle within reach, in the OCP or not;
        it must leave a certified stop; and its first command must leave a clear stop even if
        it is the last. The common case, all clear with the longest stop, takes one contact
        test of every rectangle at once; otherwise the checks run one by one, for the reason.
        """
        p, veh = self.params, self.vehicle
        longest = min(p.fallback_steps + 1, p.horizon)
        steer = float(sol.inputs[longest - 1, 1])
        arc = stopping_arc(veh, sol.states[longest], steer, p.stop_check_spacing, self.lag)
        arc_time = self._plan_times[longest - 1] + arc_times(veh, sol.states[longest, 2], arc, self.lag)
        last, last_time = self._last_command_stop(state, sol.inputs[0])
        plan = sol.states[1:]
        margins = np.concatenate([np.full(len(plan), PLAN_CHECK_SLACK),
                                  np.full(len(arc), self._stop_margin(sol.states[longest, 2])),
                                  np.full(len(last), self._stop_margin(np.abs(last[:, 2]).max()))])
        if self._clear(np.vstack([plan, arc, last]), np.concatenate([self._plan_times, arc_time, last_time]),
                       checked, margins):
            return '', CertifiedStop(now, sol.inputs[:longest].copy(), steer)
        if not self._clear(plan, self._plan_times, checked):
            return 'unsafe_plan', None
        reason, stop = self._stops(sol, state, checked, now, moving=True)
        if reason and self._moving[checked].any() and not self._brakes_clear(state, checked):
            # A moving obstacle that leaves no stop clear, braking now included (one walking at
            # the car), is no reason to brake: the plan keeps its margin from where the obstacle
            # walks, so it is the better way; its stops are certified against the rest.
            reason, stop = self._stops(sol, state, checked, now, moving=False)
            self.stops_past_moving += not reason
        return reason, stop

    def _stops(self, sol: Solution, state: np.ndarray, checked: np.ndarray, now: float,
               moving: bool) -> Tuple[str, Optional[CertifiedStop]]:
        """('', the longest certified stop) when the plan leaves one and its first command a clear last stop.

        Else (why not, None); `moving`: whether the moving obstacles count.
        """
        stop = self._certify(sol, checked, now, moving)
        if stop is None:
            return 'no_safe_stop', None
        if not self._survives_as_last(state, sol.inputs[0], checked, moving):
            return 'unsafe_if_last', None
        return '', stop

    def _brakes_clear(self, state: np.ndarray, checked: np.ndarray) -> bool:
        """Whether braking now, with the steering the car has (what a fallback does), is a clear way out.

        It must stop clear and then stand clear for prediction_stand_time: a car that stops in
        a walker's way is struck there.
        """
        arc = stopping_arc(self.vehicle, state, float(self._previous_input[1]), self.params.stop_check_spacing,
                           self.lag)
        return self._clear(arc, arc_times(self.vehicle, state[2], arc, self.lag), checked,
                           self._stop_margin(state[2]), stand=True)

    def _certify(self, sol: Solution, checked: np.ndarray, now: float, moving: bool = True) -> Optional[CertifiedStop]:
        """Return the longest certified stop the plan leaves; None when it leaves no way to stop.

        The stop is its first j inputs (the committed one and up to fallback_steps more), then
        full braking with the steering of the j-th, clear of every obstacle to standstill.
        """
        p = self.params
        for j in range(min(p.fallback_steps + 1, p.horizon), 0, -1):
            steer = float(sol.inputs[j - 1, 1])
            arc = stopping_arc(self.vehicle, sol.states[j], steer, p.stop_check_spacing, self.lag)
            times = self._plan_times[j - 1] + arc_times(self.vehicle, sol.states[j, 2], arc, self.lag)
            if self._clear(arc, times, checked, self._stop_margin(sol.states[j, 2]), moving):
                return CertifiedStop(now, sol.inputs[:j].copy(), steer)
        return None

    def _last_command_stop(self, state: np.ndarray, u: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """States (T, 4) of the car if the command of input u is the last it gets, and their times from now."""
        p = self.params
        speed, steer = self._setpoint(u, state)
        return last_command_stop(self.vehicle, state, speed, steer, p.driver_timeout, p.stop_check_spacing, self.lag)

    def _survives_as_last(self, state: np.ndarray, u: np.ndarray, checked: np.ndarray, moving: bool = True) -> bool:
        """Whether the command of input u leaves a clear stop even if no command follows it."""
        last, times = self._last_command_stop(state, u)
        return self._clear(last, times, checked, self._stop_margin(np.abs(last[:, 2]).max()), moving)

    def _clear(self, states: np.ndarray, times: np.ndarray, checked: np.ndarray, margin=PLAN_CHECK_SLACK,
               moving_too: bool = True, stand: bool = False) -> bool:
        """Whether the true footprint at each state (T, >=4) keeps `margin` from the obstacles `checked`.

        Each pose is taken against the obstacles where they are predicted at its time (`times`
        (T,), seconds from now), a moving one's margin grown by its velocity's uncertainty.
        `moving_too` false leaves the moving obstacles out; with `stand`, a pose at standstill
        (a stop's end) stays for prediction_stand_time more, where no moving one may reach it.
        """
        if not self._moving.any():
            return clear_of(self.vehicle, states, self._packed, checked, margin)
        moving = checked[self._moving[checked]]
        if not clear_of(self.vehicle, states, self._packed, checked[~self._moving[checked]], margin):
            return False
        if not moving_too or not len(moving) or not len(states):
            return True
        states, times = np.asarray(states), np.asarray(times)
        margin = np.broadcast_to(np.asarray(margin, dtype=float), (len(states),))
        standing = np.flatnonzero(states[:, 2] == 0.0) if stand else np.zeros(0, dtype=int)
        if len(standing) and len(self._stand_times):
            stay = np.repeat(standing, len(self._stand_times))
            states = np.vstack([states, states[stay]])
            times = np.concatenate([times, times[stay] + np.tile(self._stand_times, len(standing))])
            margin = np.concatenate([margin, margin[stay]])
        corners = footprint_corners(self.vehicle, states)
        # One test per motion: the pieces of one object share theirs. An obstacle moved by d
        # touches the rectangle just when the rectangle moved by -d touches the obstacle.
        motions, group = np.unique(np.column_stack([self._velocity[moving], self._spread[moving]]), axis=0,
                                   return_inverse=True)
        for g, (vx, vy, spread) in enumerate(motions):
            shift = times[:, None] * np.array([vx, vy])
            if self._packed.touches(corners - shift[:, None, :], moving[group.ravel() == g],
                                    margin + self._growth(spread, times)).any():
                return False
        return True

    def _setpoint(self, u: np.ndarray, state: np.ndarray) -> Tuple[float, float]:
        """(speed, steer) that cmd_vel carries for input u = [a, delta] from `state`.

        Behind a speed lag the setpoint leads: a held setpoint closes only part of the gap in a
        step, so it lies as much farther that the speed after the step is the plan's; standstill
        where it would lie across standstill from the plan's speed (or that is standstill).
        """
        veh, dt = self.vehicle, self.params.dt
        accel = float(np.clip(u[0], -veh.max_accel, veh.max_accel))
        speed = state[2] + accel * dt
        if self.lag > 0:
            lead = state[2] + accel * dt / lag_closes(dt, self.lag)
            speed = lead if lead * speed > 0 else 0.0
        return (float(np.clip(speed, veh.min_speed, veh.max_speed)),
                float(np.clip(u[1], -veh.max_steer, veh.max_steer)))

    def takes_effect(self, arrives: float) -> float:
        """Return when a command that reaches the driver at `arrives` takes effect: actuator_dead_time later.

        Each step is computed for that time: the state predicted to it, the reference from it.
        """
        return arrives + self.params.actuator_dead_time

    def _fallback(self, state, now, reason, checked: np.ndarray, allow_plan=True, status='',
                  solve_time=0.0, iterations=0, obstacles=0) -> ControlOutput:
        """Return the certified stop from the state the car is in.

        That is the rest of its plan part if that still checks clear, else full braking with
        the steering held (counted `no_clear_stop` when even that stop does not check clear).
        Once braking, the plan part is given up.
        """
        p, veh = self.params, self.vehicle
        self.fallbacks[reason] += 1
        stop = self._stop if allow_plan else None
        if stop is not None:
            age = int(round((now - stop.start) / p.dt))
            rest = stop.inputs[max(age, 0):]
            if len(rest):
                horizon = rollout(veh, state, rest, p.horizon, stop.steer_hold, p.dt)
                tail = stopping_arc(veh, horizon[len(rest)], stop.steer_hold, p.stop_check_spacing, self.lag)
                tail_time = self._plan_times[len(rest) - 1] + arc_times(veh, horizon[len(rest), 2], tail, self.lag)
                if (self._clear(horizon[1:len(rest) + 1], self._plan_times[:len(rest)], checked)
                        and self._clear(tail, tail_time, checked, self._stop_margin(horizon[len(rest), 2]))
                        and self._survives_as_last(state, rest[0], checked)):
                    return self._command(rest[0], state, horizon, status or reason, solve_time,
                                         iterations, reason, obstacles, now)
        self.fallbacks['brake'] += 1
        # The plan's later inputs were made for the car having followed its earlier ones; once
        # it brakes instead, replaying them would accelerate it again, with steering jumps its
        # rate-limited steering cannot make.
        self._stop = None
        # Braking commands carry standstill as the speed, and cmd_vel no steering at standstill:
        # the car keeps the steering it has, so its stop is checked with that one.
        steer = float(self._previous_input[1])
        arc = stopping_arc(veh, state, steer, p.stop_check_spacing, self.lag)
        if not self._clear(arc, arc_times(veh, state[2], arc, self.lag), checked, self._stop_margin(state[2])):
            self.fallbacks['no_clear_stop'] += 1
        accel = braking_input(veh, float(state[2]), p.dt)
        horizon = rollout(veh, state, np.zeros((0, 2)), p.horizon, steer, p.dt)
        return self._command(np.array([accel, steer]), state, horizon, status or reason, solve_time,
                             iterations, reason, obstacles, now, braking=True)

    def _command(self, u, state, horizon, status, solve_time, iterations, reason, obstacles, now,
                 braking: bool = False) -> ControlOutput:
        veh = self.vehicle
        accel = float(np.clip(u[0], -veh.max_accel, veh.max_accel))
        speed, steer = self._setpoint(u, state)
        if braking:
            # Standstill as the setpoint: the driver brakes at its limit, and keeps braking to a
            # stop even if this is the last command it gets.
            speed = 0.0
        self._previous_input = np.array([accel, steer])
        self._commands.append((now, speed, steer))
        return ControlOutput(accel=accel, steer=steer, speed=speed,
                             yaw_rate=veh.yaw_rate_for(speed, steer), horizon=np.asarray(horizon),
                             status=status, solve_time=solve_time, iterations=iterations,
                             fallback=bool(reason), reason=reason, obstacles=obstacles)
