"""The planner cores: Neural Dubins (the paper's section III-A) and the Dubins baseline.

The obstacle-unaware Dubins baseline and Neural Dubins are behind one interface usable by the
closed-loop runner and the node:

    planner = NeuralDubinsPlanner(PlannerParams(), VehicleParams())
    result = planner.plan(state, goal, obstacles, t)   # result.plan: the Plan; result.source: what made it

state [x, y, v, theta] of the rear-axle centre, goal [x, y, theta], obstacles ConvexPolygon /
Circle, t seconds. The reference is the Dubins curve from the current pose to the target,
time-parametrised at the reference speed (each pose with its time).

With the network, each step: rasterise the obstacles in the episode's scene frame, run the decoder
one tick from its carried LSTM state on the current pose, decode the target, check it (finite,
footprint clear of obstacles by `target_clearance`, reachable by a Dubins curve without a
loop), else fall back to the last good target, else to the goal (or, where the way there is
blocked, a route round: nmpcb_planner.recovery); count the fallback. An episode
starts when the goal changes: its start pose and goal fix the scene frame and the encoder's
Dubins reference. Near the goal the plan goes to the goal itself and slows to a stop there;
within `goal_tolerance` the plan holds where the car is. A goal the car's footprint cannot
stand at without touching an obstacle is refused. A car that stops coming nearer the goal (a
stall, a loop) backs out and follows a route around what blocked it; with no route at all the
goal is unreachable and the car holds (nmpcb_planner.recovery).
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
import torch

from nmpcb_common.geometry import ConvexPolygon, Obstacle, clearance
from nmpcb_common.params import param
from nmpcb_common.plan import Plan
from nmpcb_common.vehicle import VehicleParams
from nmpcb_planner.dubins import shortest_path, turn_and_straight, turn_nearest
from nmpcb_planner.encoding import decode_target, reference_features
from nmpcb_planner.grid import SceneFrame, rasterize
from nmpcb_planner.model import DecoderTick, export_torchscript, load_checkpoint
from nmpcb_planner.recovery import ObstacleMemory, Recovery, RecoveryParams


@dataclass(frozen=True)
class PlannerParams:
    model_path: str = param('', '',
                            "model checkpoint (.pt); a bare name = one shipped in the package ('' = the paper car's; "
                            'unused by the baseline)')
    reference_speed: float = param(3.0, 'm/s', 'cruise speed of the reference')
    goal_decel: float = param(1.0, 'm/s^2', 'deceleration of the reference into the goal')
    radius_factor: float = param(1.2, '', "plans' Dubins turning radius, a multiple of the car's minimum")
    path_step: float = param(0.25, 'm', 'arc-length spacing of the published plan')
    target_clearance: float = param(0.5, 'm', 'least footprint clearance at a predicted target')
    max_detour: float = param(1.5, '', 'a plan longer than this times the straight distance is a loop: rejected')
    goal_distance: float = param(0.0, 'm',
                                 "plan to the goal itself within this distance; 0 = the larger of the model's "
                                 'lookahead and two turning radii')
    goal_tolerance: float = param(1.0, 'm', 'within this distance the goal is reached and the plan holds')
    approach_tolerance: float = param(0.5, 'm',
                                      'where the goal needs a loop, a plan along one turn to within this of it '
                                      'instead of backing out to turn (less than goal_tolerance; 0: never)')
    threads: int = param(1, '', 'torch CPU threads')
    recovery: RecoveryParams = RecoveryParams()
    torchscript: bool = param(False, '',
                              "run the network's encoders (reference path, grid) compiled to TorchScript "
                              '(export_torchscript); the per-step decoder tick runs in numpy either way')

    def __post_init__(self):
        for name in ('reference_speed', 'goal_decel', 'radius_factor', 'path_step', 'max_detour', 'goal_tolerance'):
            if not getattr(self, name) > 0:
                raise ValueError(f'{name} must be positive')
        if self.target_clearance < 0 or self.goal_distance < 0 or self.threads < 1:
            raise ValueError('target_clearance and goal_distance must not be negative, threads >= 1')
        if not 0 <= self.approach_tolerance < self.goal_tolerance:
            raise ValueError('approach_tolerance must lie in [0, goal_tolerance)')


@dataclass
class PlannerResult:
    plan: Plan
    target: np.ndarray    # [x, y, theta] the plan ends at
    source: str           # network | last_target | goal | goal_reverse | hold | refused | reverse | route | unreachable
    fallback: str = ''    # why the network's target was not used ('' when it was)


class GoalRefused(ValueError):
    pass


def obstacle_key(obstacles: Sequence[Obstacle]) -> bytes:
    """Return the obstacles' geometry as bytes: equal keys, equal obstacles.

    New objects are included, as each perception message brings them, so work that depends on
    the obstacles alone can be reused.
    """
    parts = []
    for o in obstacles:
        parts.append(o.vertices.tobytes() if isinstance(o, ConvexPolygon)
                     else np.append(o.center, o.radius).tobytes())
        parts.append(b'|')
    return b''.join(parts)


class NeuralDubinsPlanner:
    """use_network=False gives the obstacle-unaware baseline: the Dubins curve to the goal."""

    def __init__(self, params: PlannerParams, vehicle: VehicleParams, use_network: bool = True):
        self.params = params
        self.vehicle = vehicle
        self.radius = params.radius_factor * vehicle.min_turning_radius
        self.fallbacks: Counter = Counter()
        self.checkpoint = load_checkpoint(params.model_path or None) if use_network else None
        if self.checkpoint is not None:
            torch.set_num_threads(params.threads)
            if params.torchscript:
                self.checkpoint.model = export_torchscript(self.checkpoint.model)
        self._geometry_cache = (None, np.zeros((0, 2)), np.zeros(0))
        self.recovery = Recovery(params.recovery, vehicle, self.radius, params.goal_decel, params.path_step,
                                 params.goal_tolerance)
        self.memory = ObstacleMemory(params.recovery.route_memory_time, params.recovery.route_resolution / 2)
        self.reset()
        self._reached = False

    # --- episode --------------------------------------------------------------------------

    def reset(self) -> None:
        """Start afresh: a new episode; the route search forgets what perception let go (an odometry jump moves it)."""
        self._goal = None
        self.recovery.reset()
        self.memory.reset()
        self._checked = (b'', b'', '')      # (goal, obstacle key, goal_problem) of the last check

    def goal_problem(self, goal, obstacles: Sequence[Obstacle]) -> str:
        """Why a goal cannot be planned to ('' when it can)."""
        goal = np.asarray(goal, dtype=float).reshape(-1)
        if goal.size != 3 or not np.all(np.isfinite(goal)):
            return f'goal must be 3 finite numbers [x, y, theta], got {goal.tolist()}'
        if self._footprint_clearance(goal, obstacles, 0.0) <= 0.0:
            return f'goal ({goal[0]:.2f}, {goal[1]:.2f}) lies inside an obstacle (the car cannot stand there)'
        return ''

    def _start_episode(self, pose: np.ndarray, goal: np.ndarray) -> None:
        self._goal = goal.copy()
        self.recovery.reset()
        self._reached = False
        self._last_target: Optional[np.ndarray] = None
        if self.checkpoint is None:
            return
        enc = self.checkpoint.encoding
        self._frame = SceneFrame(pose[:2], goal[:2], enc.min_scene_length)
        self._goal_features = self._frame.poses_to_features(goal)[0]
        reference = reference_features(self._frame, pose, goal, enc.radius_factor * self.vehicle.min_turning_radius,
                                       enc.dubins_points)
        with torch.inference_mode():
            h, c = self.checkpoint.model.encode_path(torch.from_numpy(reference.astype(np.float32))[None])
        self._state = (h[0, 0].double().numpy(), c[0, 0].double().numpy())
        self._tick = DecoderTick(self.checkpoint.model)
        self._tick_length = enc.tick * self._frame.length
        self._since_tick = self._tick_length      # the start pose is the decoder's first tick
        self._last_xy = pose[:2].copy()
        self._grid_bytes = b''
        self._obstacle_key = None

    def forget_map(self) -> None:
        """Drop the cached grid and obstacle feature Z.

        The next step then draws the grid and runs the CNN again.
        """
        self._grid_bytes = b''
        self._obstacle_key = None

    # --- the step ---------------------------------------------------------------------------

    def plan(self, state, goal, obstacles: Sequence[Obstacle], t: float, ids: Optional[Sequence] = None,
             moving: Optional[Sequence[bool]] = None) -> PlannerResult:
        """Plan one step; `ids` (stable keys of perceived obstacles) let the route search keep those perception lets go.

        `moving`: whether each obstacle is judged moving (never kept); default none.
        """
        state = np.asarray(state, dtype=float).reshape(4)
        pose = np.array([state[0], state[1], state[3]])
        goal = np.asarray(goal, dtype=float).reshape(3)
        key = self._geometry(obstacles)[0]
        if (goal.tobytes(), key) != self._checked[:2]:
            self._checked = (goal.tobytes(), key, self.goal_problem(goal, obstacles))
        problem = self._checked[2]
        if problem:
            raise GoalRefused(problem)
        if self._goal is None or not np.array_equal(goal, self._goal):
            self._start_episode(pose, goal)
        to_goal = float(np.hypot(*(goal[:2] - pose[:2])))
        if self._reached or to_goal <= self.params.goal_tolerance:
            self._reached = True
            return self._hold(pose, t)
        known = obstacles if ids is None else self.memory.update(
            obstacles, ids, [False] * len(ids) if moving is None else moving, t)
        recovering = self.recovery.step(pose, goal, known, t)
        if recovering is not None and not self.recovery.guiding:
            return PlannerResult(recovering.plan, recovering.plan.end, recovering.source)
        if self.checkpoint is None or to_goal <= self._goal_distance():
            self.recovery.release(pose, goal, t)
            return self._to_goal(pose, goal, known, t)
        target, path, fallback = self._predict(pose, obstacles, key)
        if not fallback:
            self.recovery.release(pose, goal, t)
            self._last_target = target
            return self._along(path, target, t, 'network')
        self.fallbacks[fallback] += 1
        if recovering is not None:
            return PlannerResult(recovering.plan, recovering.plan.end, recovering.source, fallback)
        if self._last_target is not None:
            path, target = self._usable(pose, self._last_target, obstacles)
            if path is not None:
                return self._along(path, target, t, 'last_target', fallback=fallback)
        to_goal = self._to_goal(pose, goal, known, t, fallback=fallback)
        round_blocked = self.recovery.round_blocked(pose, goal, to_goal.plan.poses, known, t)
        if round_blocked is not None:
            return PlannerResult(round_blocked.plan, round_blocked.plan.end, round_blocked.source, fallback)
        return to_goal

    def _goal_distance(self) -> float:
        if self.params.goal_distance > 0:
            return self.params.goal_distance
        # Two turning radii out, a Dubins curve into the goal rarely needs a loop.
        return max(self.checkpoint.encoding.lookahead * self._frame.length, 2.0 * self.radius)

    def _predict(self, pose: np.ndarray, obstacles, key: bytes) -> tuple:
        """Return the network's target, the Dubins path to it and '' — or the reason it is not usable.

        The target is [x, y, theta]. `key`: obstacle_key(obstacles).
        """
        enc = self.checkpoint.encoding
        current = self._frame.poses_to_features(pose)[0]
        if key != self._obstacle_key:     # the same obstacles draw the same grid
            grid = rasterize(obstacles, self._frame, enc.grid)
            self._obstacle_key = key
            grid_bytes = grid.tobytes()
            if grid_bytes != self._grid_bytes:      # an unchanged grid keeps its feature Z
                with torch.inference_mode():
                    z = self.checkpoint.model.encode_grid(torch.from_numpy(grid)[None])
                self._tick.condition(z[0].double().numpy(), self._goal_features)
                self._grid_bytes = grid_bytes
        out, state = self._tick(self._state, current)
        self._since_tick += float(np.hypot(*(pose[:2] - self._last_xy)))
        self._last_xy = pose[:2].copy()
        if self._since_tick >= self._tick_length:
            # The car has gone one tick of arc length: this pose joins the path so far.
            self._state = state
            self._since_tick = 0.0
        features = decode_target(current, out, enc)
        if not np.all(np.isfinite(features)):
            return None, None, 'target_not_finite'
        target = self._frame.features_to_poses(features)[0]
        if self._footprint_clearance(target, obstacles, self.params.target_clearance) < self.params.target_clearance:
            return target, None, 'target_in_obstacle'
        path, target = self._loop_free_path(pose, target)
        if path is None:
            return None, None, 'target_unreachable'
        return target, path, ''

    def _geometry(self, obstacles) -> tuple:
        """(obstacle_key, centres (n, 2), bounding radii (n,)) of the obstacles.

        The arrays are kept while the key is the same.
        """
        key = obstacle_key(obstacles)
        if key != self._geometry_cache[0]:
            centres = np.array([o.centroid for o in obstacles], dtype=float).reshape(-1, 2)
            radii = np.array([o.bounding_radius for o in obstacles], dtype=float)
            self._geometry_cache = (key, centres, radii)
        return self._geometry_cache

    def _footprint_clearance(self, pose: np.ndarray, obstacles, margin: float) -> float:
        """Clearance of the footprint at `pose`, exact for obstacles within `margin` of it.

        A bounding-circle test around the footprint's centre skips the rest; inf when none is
        that near.
        """
        v = self.vehicle
        x, y = v.footprint_centre(float(pose[0]), float(pose[1]), float(pose[2]))
        reach = float(np.hypot(v.length / 2, v.width / 2)) + margin
        _, centres, radii = self._geometry(obstacles)
        near = np.flatnonzero(np.hypot(centres[:, 0] - x, centres[:, 1] - y) - radii <= reach)
        return clearance(v.footprint(*pose), [obstacles[i] for i in near]) if len(near) else float('inf')

    def _loop_free_path(self, pose: np.ndarray, target: np.ndarray):
        """Return a Dubins path that does not loop, with the target it ends at.

        That is the path to the target — or, when that loops (longer than max_detour times the
        straight distance), to the target's position at the heading of the straight line to it,
        or along one turn and a straight to its position at whatever heading that arrives;
        (None, None) when all loop.
        """
        limit = self._loop_length(pose, target)
        bearing = float(np.arctan2(target[1] - pose[1], target[0] - pose[0]))
        for candidate in (np.asarray(target, dtype=float), np.array([target[0], target[1], bearing])):
            path = shortest_path(pose, candidate, self.radius)
            if path.length <= limit:
                return path, candidate
        path = turn_and_straight(pose, target[:2], self.radius)
        if path is not None and path.length <= limit:
            end = path.poses_at(np.array([path.length]))[0]
            return path, np.array([target[0], target[1], end[2]])
        return None, None

    def _usable(self, pose, target, obstacles):
        """(path, target) to a previous target while it lies ahead, clear and reachable.

        Reachable means without a loop; else (None, None).
        """
        if np.dot(target[:2] - pose[:2], [np.cos(pose[2]), np.sin(pose[2])]) <= 0:
            return None, None
        if self._footprint_clearance(target, obstacles, self.params.target_clearance) < self.params.target_clearance:
            return None, None
        return self._loop_free_path(pose, target)

    # --- references -----------------------------------------------------------------------

    def _to_goal(self, pose, goal, obstacles, t, fallback='') -> PlannerResult:
        """Return the plan to the goal.

        It is at the goal's heading where that needs no loop, else at the heading of the straight
        line to it (the goal counts as reached by position alone). Where both loop (the goal lies
        inside a turning circle), the network's planner takes one turn to within
        approach_tolerance of it, or backs straight out until it needs no loop (a three-point
        turn), each where clear; only else the loop.
        """
        path, reachable = self._loop_free_path(pose, goal)
        if path is None and self.checkpoint is not None:
            path, reachable = self._approach(pose, goal, obstacles)
            if path is None:
                backing = self._back_to_turn(pose, goal, obstacles, t)
                if backing is not None:
                    return backing
        if path is None:
            path, reachable = shortest_path(pose, goal, self.radius), np.asarray(goal, dtype=float)
        return self._along(path, reachable, t, 'goal', stop=True, fallback=fallback)

    def _approach(self, pose, goal, obstacles):
        """Return (path, end) of one turn to within approach_tolerance of the goal, clear, no loop; else Nones."""
        path, miss = turn_nearest(pose, goal[:2], self.radius)
        if miss > self.params.approach_tolerance or path.length > self._loop_length(pose, goal) \
                or not self._clear_way(path, obstacles):
            return None, None
        return path, path.poses_at(np.array([path.length]))[0]

    def _loop_length(self, pose, target) -> float:
        """Return the length beyond which a path to `target` is a loop: max_detour times the distance (or radius)."""
        return self.params.max_detour * max(float(np.hypot(*(target[:2] - pose[:2]))), self.radius)

    def _clear_way(self, path, obstacles) -> bool:
        """Whether the footprint along `path` keeps the route clearance from the obstacles."""
        return not self.recovery.blocks(path.sample(self.params.path_step)[0], obstacles)

    def _back_to_turn(self, pose, goal, obstacles, t) -> Optional[PlannerResult]:
        """Return the plan backing straight out to where a clear way to the goal needs no loop; else None.

        The plan runs goal_tolerance further (where clear): the controller holds the car within
        its tolerance of a plan's end.
        """
        clear = self.recovery.clear_behind(pose, obstacles)
        back = -np.array([np.cos(pose[2]), np.sin(pose[2])])
        for s in np.arange(self.params.path_step, clear + 1e-9, self.params.path_step):
            there = np.array([*(pose[:2] + s * back), pose[2]])
            ahead = self._loop_free_path(there, goal)[0]
            if ahead is not None and self._clear_way(ahead, obstacles):
                plan = self.recovery.reverse_plan(pose, min(s + self.params.goal_tolerance, clear), t)
                return PlannerResult(plan, plan.end, 'goal_reverse')
        return None

    def _along(self, path, target, t, source, stop=False, fallback='') -> PlannerResult:
        poses, s = path.sample(self.params.path_step)
        plan = Plan.along(poses, s, self.params.reference_speed, self.params.goal_decel if stop else 0.0, t0=t)
        return PlannerResult(plan, np.asarray(target, dtype=float), source, fallback)

    def _hold(self, pose, t) -> PlannerResult:
        return PlannerResult(Plan.hold(pose, t), pose.copy(), 'hold')
