"""The RDA planner baseline (Han et al., IEEE RA-L 8(3), 2023), reimplemented on CasADi's QP interface.

The paper is "RDA: An Accelerated Collision Free Motion Planner for Autonomous Navigation in
Cluttered Environments"; this is reimplemented from its published description.

A receding-horizon MPC of the kinematic bicycle (linearised about the previous solution) tracks
a given reference path: by default a global plan (A* around the obstacles in view, ending in a
turn and a straight into the goal); or the obstacle-unaware Dubins curve to the goal pose.
Collision avoidance is OBCA's: the car's true rectangle {p + R(theta) z : G z <= g} keeps a
distance d_t from each obstacle {y : A y <= b} when there are lambda >= 0, mu >= 0 with

    I = lambda^T (A p_t - b) - mu^T g - d_t >= 0,   H = G^T mu + R(theta_t)^T A^T lambda = 0,
    ||A^T lambda|| <= 1,

and the safety distance d_t in [min_sd, max_sd] is a decision variable rewarded in the cost.
ADMM splits every solve: one QP in the states, inputs and d (lambda, mu fixed; I and H enter as
augmented-Lagrangian penalties, both linearised in theta), one subproblem per obstacle in its
(lambda, mu) (the trajectory fixed; independent of each other, so parallelisable; solved in
closed form, see `_obstacle_step`), then the scaled multipliers y <- [y - I]_+ and
zeta <- zeta + H. A few iterations run per planning step, warm
started from the previous step. See docs/rda.md for the choices made where the paper leaves
room, and why.

Pure numpy + CasADi; no ROS.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Dict, List, Optional, Sequence

import casadi as ca
import numpy as np

from nmpcb_common.geometry import polygon_distance, wrap_angle
from nmpcb_common.obstacles import ObstacleSet
from nmpcb_common.params import param
from nmpcb_common.plan import Plan
from nmpcb_common.search import SearchParams, grid_path, smooth_path
from nmpcb_common.vehicle import VehicleParams
from nmpcb_planner.dubins import shortest_path, turn_and_straight

NS, NU = 4, 2              # state [x, y, v, theta] of the rear-axle centre; input [a, delta]
ROBOT_FACETS = 4           # the car's rectangle in its own frame: G z <= g
QP_SOLVERS = ('osqp', 'qrqp', 'proxqp')
REFERENCES = ('global', 'dubins')
APPROACH_DETOUR = 1.5      # a goal approach longer than this many times the path it replaces is a loop

CONVERGED = 'converged'
MAX_ITERATIONS = 'max_iterations'
FAILED = 'failed'


@dataclass(frozen=True)
class RdaParams:
    """Every tunable of the RDA planner (defaults: RDA's published defaults where it has them)."""

    horizon: int = param(10, '', 'receding horizon, steps')
    dt: float = param(0.1, 's', 'step of the model and of the plan')
    reference: str = param('global', '',
                           'reference path: global (an A* plan around the obstacles in view) | dubins '
                           '(obstacle-unaware Dubins curve to the goal pose)')
    global_resolution: float = param(0.75, 'm', 'cell size of the global A*')
    global_inflation: float = param(1.5, 'm',
                                    'the global path keeps the rear axle this far from obstacles where it can')
    global_margin: float = param(8.0, 'm', 'the global search covers the box around car and goal grown by this')
    global_approach: float = param(15.0, 'm',
                                   'the global path ends in a turn and a straight into the goal from as far back as '
                                   'this where that is clear')
    global_replan_period: float = param(1.0, 's', 'the global path is searched again this often, and on a new goal')
    cruise_speed: float = param(3.0, 'm/s', 'speed of the reference')
    goal_decel: float = param(1.0, 'm/s^2', 'deceleration of the reference to stop at the goal')
    radius_factor: float = param(1.2, '', 'Dubins turning radius, a multiple of the car minimum')
    path_step: float = param(0.25, 'm', 'arc-length sampling of the reference')
    weight_position: float = param(1.0, '1/m^2', 'tracking weight on x, y')
    weight_speed: float = param(0.5, 's^2/m^2', 'tracking weight on v')
    weight_heading: float = param(0.5, '1/rad^2', 'tracking weight on theta')
    weight_terminal: float = param(2.0, '', 'terminal tracking weight, a multiple of the stage weights')
    weight_accel: float = param(0.1, 's^4/m^2', 'input weight on a')
    weight_steer: float = param(0.1, '1/rad^2', 'input weight on delta')
    weight_steer_rate: float = param(1.0, '1/rad^2', 'weight on the change of delta per step')
    safety_reward: float = param(10.0, '1/m', 'eta: cost reward per metre of safety distance d_t, per step')
    min_sd: float = param(0.1, 'm', 'least safety distance the plan keeps from obstacles')
    max_sd: float = param(1.0, 'm', 'largest safety distance worth rewarding')
    rho_distance: float = param(2000.0, '1/m^2', 'ADMM penalty on the distance constraint I >= 0')
    rho_rotation: float = param(1.0, '', 'ADMM penalty on the rotation coupling H = 0')
    coupling_range: float = param(2.0, 'm',
                                  'the rotation coupling binds obstacles nearer the planned rectangle than this; '
                                  'farther ones leave the heading free')
    max_iterations: int = param(4, '', 'ADMM iterations per planning step at most')
    tolerance: float = param(0.02, 'm', 'ADMM stops when constraint residual and position change are below')
    max_obstacles: int = param(5, '', 'most obstacles in the problem: the nearest in range')
    circle_sides: int = param(8, '', 'sides of the circumscribed polygon standing for a circle')
    inclusion_radius: float = param(0.0, 'm',
                                    'obstacles nearer the car than this enter; 0 = auto: horizon reach at top speed + '
                                    'footprint + max_sd')
    max_steer_rate: float = param(1.5, 'rad/s', 'steering rate limit of the model')
    qp_solver: str = param('osqp', '', 'QP solver of the trajectory step: osqp | qrqp | proxqp')
    clearance_slack: float = param(0.05, 'm',
                                   'a plan nearer an obstacle than min_sd minus this (true rectangle) is not converged')
    plan_tail: bool = param(True, '',
                            'append the reference path from the horizon end to the goal, so the plan outlasts any '
                            'controller horizon')

    def __post_init__(self):
        if self.qp_solver not in QP_SOLVERS:
            raise ValueError(f'qp_solver must be one of {QP_SOLVERS}, got {self.qp_solver!r}')
        if self.reference not in REFERENCES:
            raise ValueError(f'reference must be one of {REFERENCES}, got {self.reference!r}')
        for name in ('coupling_range', 'global_resolution', 'global_inflation', 'global_margin', 'global_approach',
                     'global_replan_period', 'dt', 'cruise_speed', 'radius_factor', 'path_step', 'rho_distance',
                     'rho_rotation', 'tolerance', 'max_steer_rate', 'min_sd'):
            if not getattr(self, name) > 0:
                raise ValueError(f'{name} must be positive, got {getattr(self, name)}')
        if not self.min_sd <= self.max_sd:
            raise ValueError('need min_sd <= max_sd')
        if self.horizon < 1 or self.max_iterations < 1 or self.max_obstacles < 0 or self.circle_sides < 3:
            raise ValueError('need horizon >= 1, max_iterations >= 1, max_obstacles >= 0, circle_sides >= 3')
        for name in ('goal_decel', 'safety_reward', 'inclusion_radius', 'clearance_slack'):
            if getattr(self, name) < 0:
                raise ValueError(f'{name} must not be negative')


@dataclass
class RdaResult:
    """A plan for a controller, and how it was obtained."""

    plan: Plan
    states: np.ndarray         # (N+1, 4) the optimised horizon [x, y, v, theta]
    status: str                # converged | max_iterations | failed
    iterations: int
    solve_time: float          # wall seconds of the whole planning call
    residual: float            # largest violation of I >= 0 or H = 0 at the end [m]
    min_clearance: float       # true rectangle vs the obstacles in the problem, over the horizon [m]
    obstacles: int             # obstacles in the problem
    fallback: bool             # True: this is the last good plan standing in for a failed solve
    reason: str = ''           # why the solve failed ('' when it did not)
    reference: str = ''        # the path the plan tracked: global | dubins (no global path found)

    @property
    def source(self) -> str:
        """Return what made the plan: RDA, or its last good plan standing in for a failed solve."""
        return 'last_good' if self.fallback else 'rda'


def _rotation_t(theta):
    """R(theta)^T for symbolic or numeric theta."""
    c, s = ca.cos(theta), ca.sin(theta)
    return ca.vertcat(ca.horzcat(c, s), ca.horzcat(-s, c))


def _rotation_t_derivative(theta):
    """Return d R(theta)^T / d theta."""
    c, s = ca.cos(theta), ca.sin(theta)
    return ca.vertcat(ca.horzcat(-s, c), ca.horzcat(-c, -s))


class _Pack:
    """Named blocks of one flat parameter/decision vector."""

    def __init__(self):
        self.size = 0
        self.slices: Dict[str, tuple] = {}

    def add(self, name: str, *shape: int) -> slice:
        n = int(np.prod(shape))
        self.slices[name] = (slice(self.size, self.size + n), shape)
        self.size += n
        return self.slices[name][0]

    def view(self, vector, name: str):
        sl, shape = self.slices[name]
        return vector[sl].reshape(shape)

    def sym(self, vector, name: str):
        """Return the block as a CasADi matrix (rows x cols) from a flat symbolic vector (row-major)."""
        sl, shape = self.slices[name]
        rows, cols = (shape + (1,))[:2] if len(shape) == 1 else (shape[0], int(np.prod(shape[1:])))
        return ca.reshape(vector[sl.start:sl.stop], cols, rows).T


def _point_segment_gaps(points, starts, ends):
    """Vectors from the closest point of each segment to each point.

    points (T, P, 2), segments (T, E, 2) each -> (T, P, E, 2).
    """
    edge = ends - starts
    rel = points[:, :, None, :] - starts[:, None, :, :]
    t = np.clip(np.einsum('tpek,tek->tpe', rel, edge) / np.einsum('tek,tek->te', edge, edge)[:, None, :], 0.0, 1.0)
    return rel - t[..., None] * edge[:, None, :, :]


def _best_separating_direction(corners, vertices):
    """Per step, the unit direction n (from the obstacle towards the car) that best separates.

    It maximises min_car n.v - max_obstacle n.u: corners (T, 4, 2) of the car, vertices (V, 2)
    of the obstacle.
    """
    T = len(corners)
    obstacle = np.broadcast_to(vertices, (T,) + vertices.shape)
    # Closest-point candidates: car corners against obstacle edges, obstacle vertices against car edges.
    gaps = np.concatenate([
        _point_segment_gaps(corners, obstacle, np.roll(obstacle, -1, axis=1)).reshape(T, -1, 2),
        -_point_segment_gaps(obstacle, corners, np.roll(corners, -1, axis=1)).reshape(T, -1, 2)], axis=1)
    length = np.linalg.norm(gaps, axis=2)
    nearest = gaps[np.arange(T), np.argmin(length, axis=1)]
    # Facet normals of both (the car's flipped): the separating axes when the two overlap.
    def outward(poly):
        edge = np.roll(poly, -1, axis=1) - poly
        return np.stack([edge[..., 1], -edge[..., 0]], -1) / np.linalg.norm(edge, axis=-1, keepdims=True)
    candidates = np.concatenate([nearest[:, None, :]
                                 / np.maximum(np.linalg.norm(nearest, axis=1), 1e-12)[:, None, None],
                                 outward(obstacle), -outward(corners)], axis=1)                  # (T, K, 2)
    separation = (np.einsum('tkj,tvj->tkv', candidates, corners).min(axis=2)
                  - np.einsum('tkj,vj->tkv', candidates, vertices).max(axis=2))
    return candidates[np.arange(T), np.argmax(separation, axis=1)]


class RdaPlanner:
    """`plan(state, goal, obstacles, now, ids=None) -> RdaResult`.

    state [x, y, v, theta] of the rear-axle centre, goal [x, y, theta], obstacles ConvexPolygon /
    Circle, now in seconds, ids stable keys of the obstacles (their duals carry over between
    calls; default: identities).
    """

    def __init__(self, params: RdaParams, vehicle: VehicleParams):
        self.params = params
        self.vehicle = vehicle
        p = params
        self.N, self.M = p.horizon, p.max_obstacles
        front = vehicle.length - vehicle.rear_overhang
        self.G = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
        self.g = np.array([front, vehicle.width / 2, vehicle.rear_overhang, vehicle.width / 2])
        # The rectangle's corners in its own frame, counter-clockwise.
        self.corners = np.array([[front, vehicle.width / 2], [-vehicle.rear_overhang, vehicle.width / 2],
                                 [-vehicle.rear_overhang, -vehicle.width / 2], [front, -vehicle.width / 2]])
        self.inclusion_radius = p.inclusion_radius or (
            vehicle.max_speed * p.horizon * p.dt + vehicle.footprint_radius + p.max_sd)
        self._obstacles = ObstacleSet(p.circle_sides)
        self._build_primal()
        self.force_failure = False   # tests: make the next solves fail as a solver error would
        self.reset()

    def reset(self) -> None:
        self._last_good: Optional[RdaResult] = None
        self._last_time = -math.inf
        self._nominal_inputs: Optional[np.ndarray] = None
        self._nominal_states: Optional[np.ndarray] = None
        self._multipliers: Dict[object, dict] = {}
        self._global_path: Optional[np.ndarray] = None
        self._global_goal: Optional[np.ndarray] = None
        self._global_time = -math.inf

    # --- the QPs, built once ------------------------------------------------------------

    def _qp_options(self) -> dict:
        if self.params.qp_solver == 'osqp':
            return {'print_time': False, 'error_on_fail': False, 'warm_start_primal': True,
                    'osqp': {'verbose': False, 'eps_abs': 1e-5, 'eps_rel': 1e-5, 'max_iter': 4000,
                             'polish': True}}
        if self.params.qp_solver == 'qrqp':
            return {'print_time': False, 'error_on_fail': False, 'print_iter': False, 'print_header': False,
                    'max_iter': 200}
        return {'print_time': False, 'error_on_fail': False, 'proxqp': {'eps_abs': 1e-6}}

    def _build_primal(self) -> None:
        """Build the QP of the trajectory step.

        min tracking + inputs - eta sum d + rho_I/2 sum sigma^2 + rho_H/2 sum ||H_lin + zeta||^2
        over states, inputs, d and sigma >= [y - I]_+, subject to the linearised dynamics.

        lambda enters I and H only through A^T lambda (the separating normal n) and b^T lambda,
        and mu through G^T mu and g^T mu, so those are the parameters: any polygon fits a slot.
        """
        p, veh, N, M = self.params, self.vehicle, self.N, self.M
        P = self.ppack = _Pack()
        for name, shape in (('x0', (NS,)), ('u_prev', (NU,)), ('nom_x', (N + 1, NS)), ('nom_u', (N, NU)),
                            ('ref', (N + 1, NS)), ('active', (M,)), ('normal', (M, N, 2)), ('offset', (M, N)),
                            ('support', (M, N)), ('support_rate', (M, N)), ('g_mu', (M, N, 2)), ('coupled', (M, N)),
                            ('y', (M, N)), ('zeta', (M, N, 2))):
            P.add(name, *shape)
        W = self.wpack = _Pack()
        W.add('x', N + 1, NS)
        W.add('u', N, NU)
        W.add('d', N)
        W.add('sigma', M, N)
        w, par = ca.SX.sym('w', W.size), ca.SX.sym('p', P.size)
        X, U, d, sigma = W.sym(w, 'x'), W.sym(w, 'u'), W.sym(w, 'd'), W.sym(w, 'sigma')
        x0, u_prev = P.sym(par, 'x0'), P.sym(par, 'u_prev')
        nom_x, nom_u, ref, active = P.sym(par, 'nom_x'), P.sym(par, 'nom_u'), P.sym(par, 'ref'), P.sym(par, 'active')
        normal, offset, support = P.sym(par, 'normal'), P.sym(par, 'offset'), P.sym(par, 'support')
        support_rate = P.sym(par, 'support_rate')
        g_mu, coupled, y, zeta = P.sym(par, 'g_mu'), P.sym(par, 'coupled'), P.sym(par, 'y'), P.sym(par, 'zeta')

        xs, us = ca.SX.sym('xs', NS), ca.SX.sym('us', NU)
        f = xs + p.dt * ca.vertcat(xs[2] * ca.cos(xs[3]), xs[2] * ca.sin(xs[3]), us[0],
                                   xs[2] * ca.tan(us[1]) / veh.wheelbase)
        linear = ca.Function('linear', [xs, us], [f, ca.jacobian(f, xs), ca.jacobian(f, us)])

        cost = 0
        g, lbg, ubg = [X[0, :].T - x0], [0.0] * NS, [0.0] * NS
        weights = ca.DM([p.weight_position, p.weight_position, p.weight_speed, p.weight_heading])
        for t in range(N):
            f0, Fx, Fu = linear(nom_x[t, :].T, nom_u[t, :].T)
            g.append(X[t + 1, :].T - (f0 + Fx @ (X[t, :].T - nom_x[t, :].T) + Fu @ (U[t, :].T - nom_u[t, :].T)))
            lbg += [0.0] * NS
            ubg += [0.0] * NS
            previous = u_prev[1] if t == 0 else U[t - 1, 1]
            g.append(U[t, 1] - previous)
            lbg.append(-p.max_steer_rate * p.dt)
            ubg.append(p.max_steer_rate * p.dt)
            scale = p.weight_terminal if t == N - 1 else 1.0
            err = X[t + 1, :].T - ref[t + 1, :].T
            cost += scale * ca.sum1(weights * err ** 2)
            cost += p.weight_accel * U[t, 0] ** 2 + p.weight_steer * U[t, 1] ** 2
            cost += p.weight_steer_rate * (U[t, 1] - previous) ** 2
            # A tiny curvature on d keeps the QP strictly convex where no obstacle binds it.
            cost += -p.safety_reward * d[t] + 1e-4 * d[t] ** 2
        for m in range(M):
            for t in range(N):
                n_mt = normal[m, 2 * t:2 * t + 2].T
                pos, theta, theta0 = X[t + 1, 0:2].T, X[t + 1, 3], nom_x[t + 1, 3]
                distance = (ca.dot(n_mt, pos) - offset[m, t] - support[m, t]
                            - support_rate[m, t] * (theta - theta0) - d[t])
                g.append(sigma[m, t] + active[m] * (distance - y[m, t]))
                lbg.append(0.0)
                ubg.append(ca.inf)
                rotated = _rotation_t(theta0) @ n_mt + (theta - theta0) * (_rotation_t_derivative(theta0) @ n_mt)
                coupling = g_mu[m, 2 * t:2 * t + 2].T + rotated + zeta[m, 2 * t:2 * t + 2].T
                cost += 0.5 * p.rho_distance * sigma[m, t] ** 2
                cost += 0.5 * p.rho_rotation * coupled[m, t] * ca.sumsqr(coupling)
        g = ca.vertcat(*g)
        self._primal_lbg, self._primal_ubg = np.array(lbg), np.array(ubg)
        self._primal = ca.qpsol('rda_primal', p.qp_solver, {'x': w, 'p': par, 'f': cost, 'g': g},
                                self._qp_options())
        lbx, ubx = np.full(W.size, -np.inf), np.full(W.size, np.inf)
        W.view(lbx, 'u')[:] = [-veh.max_accel, -veh.max_steer]
        W.view(ubx, 'u')[:] = [veh.max_accel, veh.max_steer]
        W.view(lbx, 'x')[1:, 2] = veh.min_speed
        W.view(ubx, 'x')[1:, 2] = veh.max_speed
        W.view(lbx, 'd')[:] = p.min_sd
        W.view(ubx, 'd')[:] = p.max_sd
        W.view(lbx, 'sigma')[:] = 0.0
        self._primal_lbx, self._primal_ubx = lbx, ubx

    # --- obstacles ----------------------------------------------------------------------

    def _in_range(self, state, obstacles, ids) -> List[tuple]:
        """(distance, key, polygon) of the nearest obstacles, nearest first, at most max_obstacles.

        The obstacles are those within the inclusion radius of the car's true rectangle.
        """
        footprint = self.vehicle.footprint(state[0], state[1], state[3])
        reach = self.inclusion_radius
        packed = self._obstacles.update(obstacles, ids)
        found = []
        for key, obstacle, poly in zip(ids, obstacles, packed.polygons):
            if (np.hypot(*(obstacle.centroid - state[:2])) - obstacle.bounding_radius
                    > reach + self.vehicle.footprint_radius):
                continue
            distance = polygon_distance(footprint, poly)
            if distance <= reach:
                found.append((distance, key, poly))
        found.sort(key=lambda item: item[0])
        return found[:self.M]

    # --- the reference ------------------------------------------------------------------

    def _update_global_path(self, state, goal, obstacles, now) -> None:
        """With reference 'global': the A* path from the car to the goal around all obstacles in view.

        The search is the expert's, run again every global_replan_period and on a new goal. None
        when no search finds one; the Dubins curve then stands in.
        """
        p = self.params
        if p.reference != 'global':
            return
        new_goal = self._global_goal is None or not np.allclose(self._global_goal, goal)
        if not new_goal and now - self._global_time < p.global_replan_period:
            return
        pose = np.array([state[0], state[1], state[3]])
        ends = np.array([pose[:2], goal[:2]])
        bounds = np.concatenate([ends.min(axis=0) - p.global_margin, ends.max(axis=0) + p.global_margin])
        search = SearchParams(resolution=p.global_resolution)
        turn_radius = p.radius_factor * self.vehicle.min_turning_radius
        self._global_path = None
        # Beside an obstacle, or turned towards one, the strict search may find no way out.
        for inflation, circles in ((p.global_inflation, turn_radius), (p.global_inflation, 0.0),
                                   (self.vehicle.width / 2, 0.0)):
            attempt = replace(search, inflation=inflation,
                              preferred_clearance=max(search.preferred_clearance, inflation + 1.0))
            points = grid_path(pose, goal, obstacles, bounds, attempt, circles)
            if points is not None:
                path = smooth_path(points, search.smoothing_window, p.path_step)
                self._global_path = self._with_approach(path, goal, obstacles, inflation)
                break
        self._global_goal, self._global_time = goal.copy(), now

    def _with_approach(self, path, goal, obstacles, inflation) -> np.ndarray:
        """Return the path with its last stretch replaced by a turn and a straight into the goal.

        The stretch is up to global_approach long, from the path's farthest point whence that
        stays `inflation` clear of the obstacles and is no detour: the smoothed grid path may end
        in a corner tighter than the car can turn, and the car would then pass the goal aside.
        """
        p = self.params
        radius = p.radius_factor * self.vehicle.min_turning_radius
        step = np.diff(path, axis=0)
        heading = np.arctan2(step[:, 1], step[:, 0])
        remaining = np.cumsum(np.hypot(step[:, 0], step[:, 1])[::-1])[::-1]
        stride = max(int(round(1.0 / p.path_step)), 1)      # candidates a metre apart
        for i in range(0, len(step), stride):
            if remaining[i] > p.global_approach:
                continue
            approach = turn_and_straight([path[i, 0], path[i, 1], heading[i]], goal, radius)
            if approach.length > APPROACH_DETOUR * remaining[i]:
                continue
            points = approach.sample(p.path_step)[0][:, :2]
            if all(np.min(o.signed_distance(points)) >= inflation for o in obstacles):
                return np.vstack([path[:i], points])
        return path

    def _reference_path(self, pose, goal, t0) -> Plan:
        """Return the plan from `pose` on to the goal.

        It runs along the global path from its point nearest the pose (headings its tangents),
        else along the Dubins curve.
        """
        p = self.params
        if self._global_path is None:
            path = shortest_path(pose, goal, p.radius_factor * self.vehicle.min_turning_radius)
            poses, s = path.sample(p.path_step)
        else:
            rest = self._global_path[int(np.argmin(np.hypot(*(self._global_path - pose[:2]).T))):]
            step = np.diff(rest, axis=0)
            heading = np.arctan2(step[:, 1], step[:, 0])
            heading = np.append(heading, heading[-1] if len(heading) else pose[2])
            poses = np.column_stack([rest, heading])
            s = np.concatenate([[0.0], np.cumsum(np.hypot(step[:, 0], step[:, 1]))])
        return Plan.along(poses, s, p.cruise_speed, p.goal_decel, t0=t0)

    def _reference(self, state, goal, now) -> np.ndarray:
        """(N+1, 4) [x, y, v, theta] at now + k dt along the reference path from the car to the goal.

        Headings are unwrapped near the car's own, so the cost sees the short way round.
        """
        ref = self._reference_path([state[0], state[1], state[3]], goal, now).sample(now, self.N, self.params.dt)
        ref[:, 3] = state[3] + np.unwrap(wrap_angle(ref[:, 3] - state[3]))
        return ref

    # --- the plan -----------------------------------------------------------------------

    def plan(self, state, goal, obstacles: Sequence, now: float, ids: Optional[Sequence] = None) -> RdaResult:
        start = time.perf_counter()
        state = np.asarray(state, dtype=float).reshape(NS)
        goal = np.asarray(goal, dtype=float).reshape(3)
        if not (np.all(np.isfinite(state)) and np.all(np.isfinite(goal)) and math.isfinite(now)):
            return self._failed(state, now, 'nan_input', start)
        ids = [id(o) for o in obstacles] if ids is None else list(ids)
        try:
            if self.force_failure:
                raise RuntimeError('forced failure')
            return self._solve(state, goal, obstacles, ids, now, start)
        except RuntimeError as err:    # CasADi raises on evaluation errors; never let it escape
            return self._failed(state, now, 'solver_error: ' + (str(err).splitlines() or [''])[-1][:80], start)

    def _solve(self, state, goal, obstacles, ids, now, start) -> RdaResult:
        p, N, M = self.params, self.N, self.M
        state = state.copy()
        self._update_global_path(state, goal, obstacles, now)
        ref = self._reference(state, goal, now)
        state[3] = ref[0, 3] + wrap_angle(state[3] - ref[0, 3])
        nom_x, nom_u = self._nominal(state, ref, now)
        in_range = self._in_range(state, obstacles, ids)
        polygons = [poly for _, _, poly in in_range]
        keys = [key for _, key, _ in in_range]

        active = np.zeros(M)
        active[:len(polygons)] = 1.0
        y = np.zeros((M, N))
        zeta = np.zeros((M, N, 2))
        for m, key in enumerate(keys):       # the scaled multipliers carry over, moved on to now
            warm = self._multipliers.get(key)
            if warm is not None:
                shift = self._shift_index(now, warm['time'])
                y[m], zeta[m] = warm['y'][shift], warm['zeta'][shift]

        X, U, d = nom_x, nom_u, np.full(N, p.max_sd)
        residual, iterations, converged = math.inf, 0, False
        for iterations in range(1, p.max_iterations + 1):
            duals = self._obstacle_step(X, polygons)
            X_new, U, d = self._primal_step(state, X, U, ref, active, duals, y, zeta)
            change = float(np.max(np.abs(X_new[:, :2] - X[:, :2])))
            distance, coupling = self._constraints(X_new, d, duals, X)
            X = X_new
            y = np.maximum(y - distance, 0.0) * active[:, None]
            zeta = (zeta + coupling) * duals['coupled'][..., None]
            violation = np.maximum(-distance, 0.0) * active[:, None]
            residual = float(max(violation.max(initial=0.0),
                                 (np.linalg.norm(coupling, axis=2) * duals['coupled']).max(initial=0.0)))
            if residual <= p.tolerance and change <= p.tolerance:
                converged = True
                break

        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(U))):
            return self._failed(state, now, 'nan_solution', start)
        clearance = self._clearance(X, polygons)
        if clearance <= 0.0:
            return self._failed(state, now, 'plan_in_contact', start)
        if clearance < p.min_sd - p.clearance_slack:
            converged = False

        self._nominal_states, self._nominal_inputs, self._last_time = X, U, now
        self._multipliers = {key: {'time': now, 'y': y[m], 'zeta': zeta[m]} for m, key in enumerate(keys)}
        plan = RdaResult(plan=self._timed(X, goal, now), states=X,
                       status=CONVERGED if converged else MAX_ITERATIONS, iterations=iterations,
                       solve_time=time.perf_counter() - start, residual=residual, min_clearance=clearance,
                       obstacles=len(polygons), fallback=False,
                       reference='dubins' if self._global_path is None else 'global')
        self._last_good = plan
        return plan

    def _shift_index(self, now: float, then: float) -> np.ndarray:
        """Return the indices that move a horizon solved at `then` to `now` (the last step repeated)."""
        steps = max(0, int(round((now - then) / self.params.dt)))
        return np.minimum(np.arange(self.N) + steps, self.N - 1)

    def _nominal(self, state, ref, now):
        """Where the dynamics are linearised.

        The previous solution moved on to now (its last input held), else a roll-out of the
        reference speeds with zero steering.
        """
        p, N, veh = self.params, self.N, self.vehicle
        age = int(round((now - self._last_time) / p.dt)) if self._nominal_states is not None else -1
        if 0 <= age < N:
            U = self._nominal_inputs[np.minimum(np.arange(N) + age, N - 1)].copy()
        else:
            accel = np.clip(np.diff(ref[:, 2]) / p.dt, -veh.max_accel, veh.max_accel)
            U = np.column_stack([accel, np.zeros(N)])
        X = np.empty((N + 1, NS))
        X[0] = state
        for t in range(N):
            x, yy, v, th = X[t]
            a, steer = U[t]
            X[t + 1] = [x + v * math.cos(th) * p.dt, yy + v * math.sin(th) * p.dt, v + a * p.dt,
                        th + v * math.tan(steer) / veh.wheelbase * p.dt]
        return X, U

    def _obstacle_step(self, X, polygons) -> dict:
        """Each obstacle's dual subproblem, solved in closed form at the trajectory X.

        The (lambda, mu) that maximise the OBCA bound lambda^T (A p - b) - mu^T g subject to
        H = 0 and ||A^T lambda|| <= 1. For a unit direction n = A^T lambda the bound is the
        separation of the two polygons along n, min_car n.v - max_obstacle n.u; the best n is the
        closest-point direction when they are apart (the bound is then the exact distance), else
        the least-penetrating facet normal. Obstacles are independent: parallelisable.

        Returns per (obstacle, step): normal n = A^T lambda, offset b^T lambda = max_u n.u,
        support g^T mu (so that I = n.p - offset - support - d), its rate as the car turns
        (the support of the rectangle's nearest corner; with mu following the rotation this is
        the bound's exact first-order change, which the trajectory step puts into I), G^T mu =
        -R^T n, and whether the rotation coupling H = 0 binds (coupled): only where the
        polygons are nearer than coupling_range. Farther away the dual has room to follow any
        rotation, and holding it fixed would only damp the car's turning.
        """
        M, N = self.M, self.N
        normal = np.zeros((M, N, 2))
        offset = np.zeros((M, N))
        support = np.zeros((M, N))
        support_rate = np.zeros((M, N))
        g_mu = np.zeros((M, N, 2))
        coupled = np.zeros((M, N))
        pos, theta = X[1:, :2], X[1:, 3]
        c, s = np.cos(theta), np.sin(theta)
        rotation = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)          # (N, 2, 2)
        corners = pos[:, None, :] + np.einsum('tij,kj->tki', rotation, self.corners)   # (N, 4, 2)
        for m, poly in enumerate(polygons):
            n = _best_separating_direction(corners, poly.vertices)                    # (N, 2)
            normal[m] = n
            offset[m] = (n @ poly.vertices.T).max(axis=1)
            reach = np.einsum('tk,tvk->tv', n, corners)
            nearest = np.argmin(reach, axis=1)
            nearest_reach = reach[np.arange(N), nearest]
            support[m] = np.einsum('tk,tk->t', n, pos) - nearest_reach
            # How the support moves as the car turns about the rear axle (its nearest corner).
            turned = np.einsum('tij,tj->ti', rotation, self.corners[nearest][:, ::-1] * [-1.0, 1.0])
            support_rate[m] = -np.einsum('tk,tk->t', n, turned)
            g_mu[m] = -np.einsum('tji,tj->ti', rotation, n)
            coupled[m] = nearest_reach - offset[m] < self.params.coupling_range     # the separation
        return {'normal': normal, 'offset': offset, 'support': support, 'support_rate': support_rate,
                'g_mu': g_mu, 'coupled': coupled}

    def _primal_step(self, state, nom_x, nom_u, ref, active, duals, y, zeta):
        P, W = self.ppack, self.wpack
        par = np.zeros(P.size)
        u_prev = self._nominal_inputs[0] if self._nominal_inputs is not None else np.zeros(NU)
        for name, value in (('x0', state), ('u_prev', u_prev), ('nom_x', nom_x), ('nom_u', nom_u),
                            ('ref', ref), ('active', active), ('y', y), ('zeta', zeta), *duals.items()):
            P.view(par, name)[:] = value
        w0 = np.zeros(W.size)
        W.view(w0, 'x')[:] = nom_x
        W.view(w0, 'u')[:] = nom_u
        W.view(w0, 'd')[:] = self.params.max_sd
        lbx, ubx = self._primal_lbx.copy(), self._primal_ubx.copy()
        # The current speed may lie outside the limits for a moment; the model starts from it.
        W.view(lbx, 'x')[0, 2] = min(state[2], self.vehicle.min_speed)
        W.view(ubx, 'x')[0, 2] = max(state[2], self.vehicle.max_speed)
        sol = self._primal(x0=w0, p=par, lbx=lbx, ubx=ubx, lbg=self._primal_lbg, ubg=self._primal_ubg)
        self._check(self._primal, 'trajectory step')
        w = np.array(sol['x']).ravel()
        return W.view(w, 'x').copy(), W.view(w, 'u').copy(), W.view(w, 'd').copy()

    @staticmethod
    def _check(solver, what: str) -> None:
        stats = solver.stats()
        if not stats.get('success', False):
            raise RuntimeError(f'{what}: {stats.get("return_status", "failed")}')

    @staticmethod
    def _constraints(X, d, duals, X_dual):
        """I (M, N) and H (M, N, 2) at the trajectory X.

        The duals are those of the obstacle step (taken at X_dual).
        """
        pos, theta = X[1:, :2], X[1:, 3]
        n = duals['normal']
        distance = (np.einsum('mtk,tk->mt', n, pos) - duals['offset'] - duals['support']
                    - duals['support_rate'] * (theta - X_dual[1:, 3])[None, :] - d[None, :])
        c, s = np.cos(theta), np.sin(theta)
        rotated = np.stack([c * n[..., 0] + s * n[..., 1], -s * n[..., 0] + c * n[..., 1]], axis=-1)
        return distance, duals['g_mu'] + rotated

    def _clearance(self, X, polygons) -> float:
        if not polygons:
            return math.inf
        return min(polygon_distance(self.vehicle.footprint(x, yy, th), poly)
                   for x, yy, _, th in X[1:] for poly in polygons)

    def _timed(self, X, goal, now) -> Plan:
        """Return the horizon as poses at now + k dt, then (plan_tail) the Dubins path on to the goal."""
        times = now + self.params.dt * np.arange(self.N + 1)
        poses = np.column_stack([X[:, 0], X[:, 1], wrap_angle(X[:, 3])])
        speeds = X[:, 2].copy()
        if self.params.plan_tail:
            tail = self._reference_path(poses[-1], goal, times[-1])
            if len(tail.times) > 1:
                times = np.concatenate([times, tail.times[1:]])
                poses = np.vstack([poses, tail.poses[1:]])
                speeds = np.concatenate([speeds, tail.speeds[1:]])
        return Plan(times, poses, speeds)

    def _failed(self, state, now, reason, start) -> RdaResult:
        """Return the last good plan; with none, a plan that holds the current pose: stop.

        The last good plan's times are absolute, so a controller reads it shifted to now.
        """
        elapsed = time.perf_counter() - start
        last = self._last_good
        if last is not None:
            return RdaResult(plan=last.plan, states=last.states,
                           status=FAILED, iterations=0, solve_time=elapsed, residual=math.inf,
                           min_clearance=last.min_clearance, obstacles=last.obstacles, fallback=True,
                           reason=reason, reference=last.reference)
        pose = state[[0, 1, 3]] if np.all(np.isfinite(state)) else np.zeros(3)
        still = np.tile(np.nan_to_num(state), (self.N + 1, 1))
        return RdaResult(plan=Plan.hold(pose, now if math.isfinite(now) else 0.0), states=still, status=FAILED,
                         iterations=0, solve_time=elapsed, residual=math.inf,
                         min_clearance=math.nan, obstacles=0, fallback=True, reason=reason)


class ClosedLoopRda:
    """The planner interface of nmpcb_evaluation.closed_loop, counting the solve statuses for the benchmarks."""

    def __init__(self, vehicle: VehicleParams, params: RdaParams = RdaParams()):
        self.planner = RdaPlanner(params, vehicle)
        self.statuses: Dict[str, int] = {}
        self.solve_ms: List[float] = []

    def reset(self) -> None:
        self.planner.reset()
        self.statuses = {}
        self.solve_ms = []

    def plan(self, state, goal, obstacles, t, ids=None, moving=None) -> 'RdaResult':
        """Plan one step; `ids` and `moving` (perceived keys) are left out, as the benches have always run RDA."""
        result = self.planner.plan(state, goal, obstacles, t)
        self.statuses[result.status] = self.statuses.get(result.status, 0) + 1
        self.solve_ms.append(result.solve_time * 1e3)
        return result


def closed_loop_planner(vehicle: VehicleParams, params: RdaParams = RdaParams()) -> ClosedLoopRda:
    return ClosedLoopRda(vehicle, params)
