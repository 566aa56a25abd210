"""The optimal control problem of the paper, built once on CasADi and solved many times.

One builder for the states, inputs, dynamics (eq. 25), costs (eq. 26) and the relaxation omega;
the obstacle-avoidance constraints come from the formulation's block (nmpcb_controller.formulations:
``mdd1``, MDD-I, the default; ``mdd2``, MDD-II; ``mpc_dcbf``, the primal DCBF baseline).

Decision variables are ordered stage by stage (x_0, u_0, x_1, u_1, ..., x_N) and the constraints
as dynamics-then-path per stage, so that fatrop can use the OCP structure; the state carries the
previous input so that the input-rate cost is stage-wise. Obstacles are parameters: K slots of
`facets_per_obstacle` halfspaces. One problem is built per slot count K = 0..max_obstacles and
the controller solves the one that fits the obstacles in range, because an empty (dummy) slot
costs the solver as much as a real one. A slot holds the facets that face the predicted horizon;
leaving the others out enlarges the obstacle, so the dual bound stays a lower bound on the true
distance (conservative), and it is exact while the nearest point lies on a kept facet.

No ROS here.
"""
from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional

import casadi as ca
import numpy as np

from nmpcb_common.params import param
from nmpcb_common.vehicle import VehicleParams, stopping_distance
from nmpcb_controller import formulations

# Solution.status of an unconverged solve used because its iterate is feasible.
FEASIBLE_STATUS = 'feasible_unconverged'
SOLVERS = ('ipopt_default', 'ipopt', 'ipopt_jit', 'fatrop', 'fatrop_jit')

NX = 6      # stage state: x, y, v, theta of the rear-axle centre, then the previous a, delta
NU = 2      # input: a, delta
# An unused row of a slot: 0^T y <= PAD_OFFSET never binds, and its dual is driven to 0.
PAD_OFFSET = 100.0


@dataclass(frozen=True)
class MpcParams:
    """Every tunable of the controller (defaults: the paper's values where it gives them)."""

    formulation: str = param('mdd1', '', 'obstacle avoidance: ' + ' | '.join(formulations.NAMES))
    solver: str = param('fatrop_jit', '',
                        'ipopt_default (the paper: default options, cold start) | ipopt | ipopt_jit | fatrop | '
                        'fatrop_jit')
    horizon: int = param(11, '', 'N, prediction steps')
    cbf_horizon: int = param(10, '', 'N_CBF, steps with obstacle constraints (<= N)')
    gamma: float = param(0.9, '', 'DCBF decay rate per step, 0 <= gamma < 1')
    dt: float = param(0.1, 's', 'step of the prediction model and of control')
    weight_position: float = param(1.0, '1/m^2', 'tracking weight on x and y')
    weight_speed: float = param(1.0, 's^2/m^2', 'tracking weight on v')
    weight_heading: float = param(1.0, '1/rad^2', 'tracking weight on theta')
    weight_accel: float = param(0.1, 's^4/m^2', 'input weight on a')
    weight_steer: float = param(0.1, '1/rad^2', 'input weight on delta')
    weight_accel_rate: float = param(0.1, 's^4/m^2', 'input-rate weight on a (per step)')
    weight_steer_rate: float = param(1.0, '1/rad^2', 'input-rate weight on delta (per step)')
    weight_terminal: float = param(2.0, '', 'terminal weight, a multiple of the tracking weights')
    weight_slack: float = param(10.0, '', 'p_omega of the relaxation cost p_omega (omega - 1)^2')
    clearance_margin: float = param(0.3, 'm', 'distance the true footprint keeps from obstacles')
    inclusion_radius: float = param(0.0, 'm',
                                    'D_safe: obstacles nearer than this enter the OCP; 0 = auto: braking distance + '
                                    'horizon reach + footprint + margin')
    max_obstacles: int = param(3, '', 'most obstacle slots in the OCP: the nearest ones in range enter')
    facets_per_obstacle: int = param(3, '',
                                     'halfspaces per slot: the facets facing the horizon (fewer = larger obstacle, '
                                     'safe)')
    circle_sides: int = param(8, '', 'sides of the circumscribed polygon that stands for a circle')
    footprint_discs: int = param(2, '', 'mpc_dcbf: discs along the car axis, each covering its piece of the car')
    cover_tolerance: float = param(0.1, 'm', 'mdd1: how much wider than the car its capsule cover is (its two '
                                   'centres move in from the bumpers as this grows)')
    dual_bound: float = param(10.0, '', 'upper bound of the dual variables (keeps unused rows bounded)')
    dcbf_sharpness: float = param(10.0, '1/m', 'mpc_dcbf: log-sum-exp sharpness of the smooth distance')
    max_steer_rate: float = param(1.5, 'rad/s', 'steering rate limit in the model (the car has one)')
    max_iter: int = param(100, '', 'solver iteration limit')
    tolerance: float = param(1e-4, '', 'solver tolerance (tuned solvers)')
    acceptable_tolerance: float = param(1e-3, '', 'solver acceptable tolerance (tuned solvers)')
    feasible_tolerance: float = param(1e-4, '',
                                      'an unconverged solve whose iterate violates no bound or constraint by more than'
                                      ' this is used (as feasible, not optimal; the plan checks still apply); 0 = only'
                                      ' converged solves')
    codegen_dir: str = param('', '', "cache of compiled OCPs for the *_jit solvers; '' = ~/.cache/nmpcb/codegen")
    deadline: float = param(0.05, 's', 'wall-time budget of one solve; a later result is not used')
    fallback_steps: int = param(5, '',
                                'steps the previous plan may stand in for a failed solve before the car brakes (as '
                                'much as checks clear)')
    stop_margin: float = param(0.1, 'm',
                               'clearance of the true footprint that the braking part of a certified stop keeps')
    stop_headway: float = param(0.15, 's',
                                "a stop also keeps the distance the car covers in this time at the stop's starting "
                                "speed: the share of the driver's latency and its speed loop's lag, which the "
                                'braking model leaves out (never more than the gap the car has)')
    stop_check_spacing: float = param(0.1, 'm', 'travel between checked poses of a stop')
    predict_obstacles: bool = param(True, '',
                                    'moving obstacles (a velocity from obstacles/tracks) are predicted along the '
                                    'horizon and the stop checks, their margin growing with the velocity\'s '
                                    'uncertainty; false = every obstacle stays where it was seen')
    prediction_margin_gain: float = param(1.0, '',
                                          "standard deviations of a moving obstacle's speed estimate by which its "
                                          'margin grows per second of prediction')
    prediction_margin_cap: float = param(0.3, 'm', 'most a moving obstacle\'s margin grows by')
    prediction_stand_time: float = param(2.0, 's',
                                         'a solve whose stops a moving obstacle reaches is refused for braking only if '
                                         'the braking car then stands clear of them this long (one that stops in a '
                                         "walker's way is struck there); else it is used, its stops certified against "
                                         'the rest')
    driver_timeout: float = param(0.2, 's',
                                  "the driver's cmd_vel watchdog: every command must leave a clear stop even if it is "
                                  'the last (the car holds it this long, then brakes); 0 = trust the next command to '
                                  'come')
    actuator_dead_time: float = param(0.0, 's',
                                      'from a command reaching the driver to the car beginning to follow it (the bus, '
                                      "the driver, the ESC; `nmpcb check BAG` identifies it: speed_response's "
                                      'dead_time_s): each step is computed for the state the car will be in then')
    speed_time_constant: float = param(0.0, 's',
                                       "first-order lag of the car's speed behind cmd_vel's, within the acceleration "
                                       "limit (speed_response's time_constant_s): setpoints lead by it, the state "
                                       'prediction and every stop follow it; 0 = the contract, tracked at the limit')

    def __post_init__(self):
        chosen = formulations.formulation(self.formulation)
        if self.solver not in SOLVERS:
            raise ValueError(f'solver must be one of {SOLVERS}, got {self.solver!r}')
        if chosen.couples_stages and self.solver.startswith('fatrop'):
            raise ValueError(f'{self.formulation} couples consecutive stages in its constraint; use an ipopt solver')
        if not 1 <= self.cbf_horizon <= self.horizon - 1:
            raise ValueError('cbf_horizon must lie in [1, horizon - 1]')
        if not 0 <= self.gamma < 1:
            raise ValueError('gamma must satisfy 0 <= gamma < 1')
        for name in ('dt', 'deadline', 'dual_bound', 'stop_check_spacing', 'dcbf_sharpness', 'max_steer_rate',
                     'tolerance', 'acceptable_tolerance'):
            if not getattr(self, name) > 0:
                raise ValueError(f'{name} must be positive')
        if min(self.clearance_margin, self.cover_tolerance, self.inclusion_radius, self.stop_margin, self.stop_headway,
               self.feasible_tolerance, self.driver_timeout, self.prediction_margin_gain,
               self.prediction_margin_cap, self.prediction_stand_time, self.actuator_dead_time,
               self.speed_time_constant) < 0:
            raise ValueError('clearance_margin, cover_tolerance, inclusion_radius, stop_margin, stop_headway, '
                             'feasible_tolerance, driver_timeout, actuator_dead_time, speed_time_constant and the '
                             'prediction_* parameters must not be negative')
        if (self.max_obstacles < 0 or self.facets_per_obstacle < 1 or self.footprint_discs < 1
                or self.fallback_steps < 0 or self.circle_sides < 3):
            raise ValueError('need max_obstacles >= 0, facets_per_obstacle >= 1, footprint_discs >= 1, '
                             'fallback_steps >= 0, circle_sides >= 3')


def stop_reach(params: MpcParams, vehicle: VehicleParams) -> float:
    """How far obstacles matter to the car now.

    That is what the horizon can reach at top speed, plus the braking distance (an obstacle
    must be seen before the car is committed to it, behind its speed lag), plus the car's extent
    and margin.
    """
    reach = vehicle.max_speed * params.horizon * params.dt
    braking = stopping_distance(vehicle.max_speed, vehicle.max_accel, params.speed_time_constant)
    return reach + braking + vehicle.footprint_radius + params.clearance_margin


def effective_inclusion_radius(params: MpcParams, vehicle: VehicleParams) -> float:
    """D_safe: the parameter, or `stop_reach` when it is 0 (auto)."""
    return params.inclusion_radius if params.inclusion_radius > 0 else stop_reach(params, vehicle)


class _Layout:
    """Where each named block of a flat vector lives: index arrays of shape (stages, ...) per name.

    They let a solution be shifted by a stage and moved between slot assignments with a few
    numpy takes.
    """

    def __init__(self):
        self.size = 0
        self._parts: Dict[str, List[np.ndarray]] = {}
        self.stages: Dict[str, List[int]] = {}

    def add(self, name: str, stage: int, shape) -> np.ndarray:
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        n = int(np.prod(shape))
        index = np.arange(self.size, self.size + n).reshape(shape)
        self._parts.setdefault(name, []).append(index)
        self.stages.setdefault(name, []).append(stage)
        self.size += n
        return index

    def freeze(self) -> None:
        self.index = {name: np.stack(parts) for name, parts in self._parts.items()}


@dataclass
class Solution:
    states: np.ndarray        # (N+1, 4) predicted [x, y, v, theta]
    inputs: np.ndarray        # (N, 2) [a, delta]
    success: bool             # converged, or an unconverged iterate within feasible_tolerance
    status: str
    iterations: int
    solve_time: float         # wall seconds of the solver call
    w: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    problem: 'MpcProblem'


# Variables and constraints not of an obstacle slot; every other block is one slot's.
_STAGE_VARS = ('x', 'u')
_STAGE_CONS = ('dyn', 'init', 'steer_rate')


class MpcProblem:
    """The OCP for one formulation and solver with `slots` obstacle slots, built once.

    `solve(state, previous_input, reference, A, b, h, m, warm)`: state [x, y, v, theta], previous
    input [a, delta], reference (N+1, 4) of [x, y, v, theta], halfspaces A (K, S, 2) of the K
    slots with their offsets b (K, N_CBF + 1, S) at each step 0..N_CBF (where each obstacle is
    predicted to be then, grown by its uncertainty), h (K, D) the distances at the current state
    and m (K, D) the margins kept this step (see `decay_start`), warm the (w, lam_g, lam_x) of
    `warm_start`.
    """

    def __init__(self, params: MpcParams, vehicle: VehicleParams, slots: int):
        self.params = params
        self.vehicle = vehicle
        self.block = formulations.load(params.formulation)(params, vehicle)
        self.cover = self.block.cover
        self.K, self.S, self.D = slots, params.facets_per_obstacle, self.block.columns
        self._build()

    # --- construction -------------------------------------------------------------------

    def _build(self) -> None:
        p, veh = self.params, self.vehicle
        N, Nc, K, S, D = p.horizon, p.cbf_horizon, self.K, self.S, self.D
        lay, glay = _Layout(), _Layout()

        x0 = ca.SX.sym('x0', 4)
        u_prev = ca.SX.sym('u_prev', 2)
        ref = ca.SX.sym('ref', 4, N + 1)
        A = ca.SX.sym('A', K * S, 2)
        # One offset per halfspace and step 0..N_CBF: an obstacle that moves translates its
        # halfspaces (b + A d) and one whose velocity is uncertain grows (b + growth) along the
        # horizon; a static one has the same b at every step.
        b = ca.SX.sym('b', K * S, Nc + 1)
        h = ca.SX.sym('h', K * D)
        m = ca.SX.sym('m', K * D)
        params = ca.vertcat(x0, u_prev, ca.vec(ref), ca.vec(A), ca.vec(b), h, m)

        w, lbw, ubw = [], [], []
        g, lbg, ubg = [], [], []

        def var(name, stage, shape, lo, hi):
            index = lay.add(name, stage, shape)
            w.append(ca.SX.sym(f'{name}{stage}', index.size))
            lbw.extend(np.broadcast_to(lo, index.shape).ravel())
            ubw.extend(np.broadcast_to(hi, index.shape).ravel())
            return w[-1]

        def con(name, stage, expr, shape, lo, hi):
            index = glay.add(name, stage, shape)
            g.append(ca.vec(expr))
            lbg.extend([lo] * index.size)
            ubg.extend([hi] * index.size)
            return index.size

        inf = np.inf
        x_lo = [-inf, -inf, veh.min_speed, -inf, -veh.max_accel, -veh.max_steer]
        x_hi = [inf, inf, veh.max_speed, inf, veh.max_accel, veh.max_steer]
        u_lo, u_hi = [-veh.max_accel, -veh.max_steer], [veh.max_accel, veh.max_steer]
        q = np.array([p.weight_position, p.weight_position, p.weight_speed, p.weight_heading])
        r = np.array([p.weight_accel, p.weight_steer])
        rd = np.array([p.weight_accel_rate, p.weight_steer_rate])
        rate = p.max_steer_rate * p.dt

        cost = 0
        nu_stage, ng_stage = [], []
        Xk = var('x', 0, NX, -inf, inf)      # pinned to the measured state by 'init'
        Xprev = None
        for k in range(N + 1):
            err = Xk[:4] - ref[:, k]
            cost += (p.weight_terminal if k == N else 1.0) * ca.sum1(q * err ** 2)
            if k == N:
                break
            Uk = var('u', k, NU, u_lo, u_hi)
            nu_k = NU
            cost += ca.sum1(r * Uk ** 2) + ca.sum1(rd * (Uk - Xk[4:6]) ** 2)
            path = []
            if k == 0:
                path.append(('init', Xk - ca.vertcat(x0, u_prev), NX, 0.0, 0.0))
            path.append(('steer_rate', Uk[1] - Xk[5], 1, -rate, rate))
            if 1 <= k <= Nc and K > 0:
                omega = var('omega', k, (K, D), 0.0, np.inf)
                extra, blocks = self.block.stage(k, K, S, Xk, Xprev, A, b, h, m, omega, var)
                nu_k += K * D + extra
                path.extend(blocks)
                cost += p.weight_slack * ca.sumsqr(omega - 1)
            nu_stage.append(nu_k)
            Xn = var('x', k + 1, NX, x_lo, x_hi)
            # Dynamics (eq. 25, explicit Euler) as x_{k+1} - f(x_k, u_k) = 0; the path
            # constraints of stage k follow (the row order fatrop's structure expects).
            xk, yk, vk, thk = Xk[0], Xk[1], Xk[2], Xk[3]
            f = ca.vertcat(xk + vk * ca.cos(thk) * p.dt, yk + vk * ca.sin(thk) * p.dt,
                           vk + Uk[0] * p.dt, thk + vk * ca.tan(Uk[1]) / veh.wheelbase * p.dt, Uk)
            con('dyn', k, Xn - f, NX, 0.0, 0.0)
            ng_stage.append(sum(con(name, k, e, shape, lo, hi) for name, e, shape, lo, hi in path))
            Xprev, Xk = Xk, Xn
        nu_stage.append(0)
        ng_stage.append(0)

        lay.freeze()
        glay.freeze()
        self.layout, self.glayout = lay, glay
        self._nlp = {'x': ca.vertcat(*w), 'p': params, 'f': cost, 'g': ca.vertcat(*g)}
        self._constraints = ca.Function('constraints', [self._nlp['x'], params], [self._nlp['g']])
        self.lbw, self.ubw = np.array(lbw, dtype=float), np.array(ubw, dtype=float)
        self.lbg, self.ubg = np.array(lbg, dtype=float), np.array(ubg, dtype=float)
        self._structure = dict(N=N, nx=[NX] * (N + 1), nu=nu_stage, ng=ng_stage)
        self._solver = self._make_solver()
        self._bind_buffers()

    def _bind_buffers(self) -> None:
        """Bind the solver's inputs and outputs to numpy arrays once.

        A call through CasADi's buffer reads and writes them in place, where a keyword call
        converts eight arrays to DM and back each time (0.3 ms of a 2.7 ms solve, measured).
        """
        self._buffer, self._run = self._solver.buffer()
        n_p = self._nlp['p'].numel()
        self._in = {'x0': np.zeros(self.layout.size), 'p': np.zeros(n_p), 'lbx': self.lbw, 'ubx': self.ubw,
                    'lbg': self.lbg, 'ubg': self.ubg, 'lam_x0': np.zeros(self.layout.size),
                    'lam_g0': np.zeros(len(self.lbg))}
        self._out = {name: np.zeros(self._solver.size1_out(i)) for i, name in enumerate(self._solver.name_out())}
        for i, name in enumerate(self._solver.name_in()):
            self._buffer.set_arg(i, memoryview(self._in[name]))
        for i, name in enumerate(self._solver.name_out()):
            self._buffer.set_res(i, memoryview(self._out[name]))

    def _make_solver(self):
        p = self.params
        plugin = 'fatrop' if p.solver.startswith('fatrop') else 'ipopt'
        opts = {'print_time': False, 'error_on_fail': False}
        if plugin == 'fatrop':
            st = self._structure
            # fatrop needs its acceptable tolerance, or it stalls to max_iter on good points.
            opts.update(structure_detection='manual', N=st['N'], nx=st['nx'], nu=st['nu'], ng=st['ng'],
                        equality=(self.lbg == self.ubg).tolist(),
                        fatrop={'print_level': 0, 'max_iter': p.max_iter, 'tol': p.tolerance,
                                'tol_acceptable': p.acceptable_tolerance, 'acceptable_iter': 3,
                                'mu_init': 1e-2})
        else:
            ipopt = {'print_level': 0, 'sb': 'yes', 'max_wall_time': p.deadline}
            if p.solver != 'ipopt_default':
                ipopt.update({'warm_start_init_point': 'yes', 'warm_start_bound_push': 1e-6,
                              'warm_start_bound_frac': 1e-6, 'warm_start_slack_bound_push': 1e-6,
                              'warm_start_slack_bound_frac': 1e-6, 'warm_start_mult_bound_push': 1e-6,
                              'mu_init': 1e-3, 'mu_strategy': 'adaptive', 'tol': p.tolerance,
                              'acceptable_tol': p.acceptable_tolerance, 'acceptable_iter': 3,
                              'max_iter': p.max_iter})
            opts['ipopt'] = ipopt
        if p.solver.endswith('_jit'):
            return ca.nlpsol('mpc', plugin, self._compiled(plugin, opts), opts)
        return ca.nlpsol('mpc', plugin, self._nlp, opts)

    def _compiled(self, plugin: str, opts: dict) -> str:
        """Return the NLP's functions compiled to a shared library (gcc -O2), cached on disk.

        The cache is keyed by a hash of the NLP itself (its expression graph, the solver and its
        structure, the CasADi version), so that a restart does not pay the compiler again and a
        changed problem never runs an old library.
        """
        nlp = ca.Function('nlp', [self._nlp['x'], self._nlp['p']], [self._nlp['f'], self._nlp['g']])
        key = hashlib.sha1(repr((ca.__version__, plugin, self._structure, nlp.serialize())).encode()).hexdigest()[:16]
        directory = Path(self.params.codegen_dir or Path(os.environ.get('XDG_CACHE_HOME', Path.home() / '.cache'))
                         / 'nmpcb' / 'codegen')
        library = directory / f'mpc_{key}.so'
        if library.exists():
            return str(library)
        directory.mkdir(parents=True, exist_ok=True)
        plain = ca.nlpsol('mpc', plugin, self._nlp, opts)
        with tempfile.TemporaryDirectory(dir=directory) as work:
            cwd = os.getcwd()
            os.chdir(work)     # CasADi writes generated code into the working directory
            try:
                source = plain.generate_dependencies(f'mpc_{key}.c', {'with_header': False})
            finally:
                os.chdir(cwd)
            built = Path(work) / library.name
            subprocess.run(['gcc', '-O2', '-fPIC', '-shared', str(Path(work) / source), '-o', str(built)],
                           check=True, capture_output=True)
            os.replace(built, library)     # atomic: parallel builders never see half a file
        return str(library)

    # --- numbers in, numbers out --------------------------------------------------------

    def warm_start(self, state, previous_input, guess: np.ndarray, A: np.ndarray, b: np.ndarray,
                   prev: Optional[Solution], slot_source: np.ndarray, facet_source: np.ndarray):
        """(w, lam_g, lam_x) for the next solve.

        With `prev` (and a warm-starting solver): its primal and multipliers shifted one stage;
        slot s takes the old slot slot_source[s] and its facets facet_source[s] (-1: new). New
        slots start from feasible duals at the `guess` states (N+1, 4): weight 1 on the facet
        facing each point. Without: a cold start along the guess, at the current speed. A (K, S,
        2) and b (K, N_CBF + 1, S) are the halfspaces of `solve`.
        """
        lay, glay = self.layout.index, self.glayout.index
        w = np.zeros(self.layout.size)
        lam_g = np.zeros(len(self.lbg))
        lam_x = np.zeros(self.layout.size)
        warm = prev is not None and self.params.solver != 'ipopt_default'
        fresh = np.ones(self.K, dtype=bool)
        if warm:
            old, olay, oglay = prev.problem, prev.problem.layout.index, prev.problem.glayout.index
            for name in ('x', 'u'):
                src = olay[name][_shifted(len(olay[name]))]
                w[lay[name]], lam_x[lay[name]] = prev.w[src], prev.lam_x[src]
            for name in ('dyn', 'init', 'steer_rate'):
                lam_g[glay[name]] = prev.lam_g[oglay[name][_shifted(len(oglay[name]))]]
            for s, t in enumerate(slot_source):
                if t < 0 or t >= old.K:
                    continue
                fresh[s] = False
                for name in (n for n in lay if n not in _STAGE_VARS):
                    src = olay[name][_shifted(len(olay[name])), t]
                    if name == 'lam':     # one dual per facet: each follows its facet
                        keep = facet_source[s] >= 0
                        src = src[:, np.where(keep, facet_source[s], 0)]
                        w[lay[name][:, s]] = np.where(keep, prev.w[src], 0.0)
                        lam_x[lay[name][:, s]] = np.where(keep, prev.lam_x[src], 0.0)
                    else:
                        w[lay[name][:, s]], lam_x[lay[name][:, s]] = prev.w[src], prev.lam_x[src]
                for name in (n for n in glay if n not in _STAGE_CONS):
                    lam_g[glay[name][:, s]] = prev.lam_g[oglay[name][_shifted(len(oglay[name])), t]]
        else:
            N = self.params.horizon
            states = np.column_stack([guess[:, :2], np.full(N + 1, state[2]), guess[:, 3],
                                      np.tile(previous_input, (N + 1, 1))])
            w[lay['x']] = states
        w[lay['x'][0]] = np.concatenate([state, previous_input])
        for s in np.flatnonzero(fresh):
            self._init_slot(w, s, guess, A[s], b[s])
        return w, lam_g, lam_x

    def _init_slot(self, w, slot, states, A, b) -> None:
        lay = self.layout.index
        if 'omega' not in lay:
            return
        w[lay['omega'][:, slot]] = 1.0
        self.block.initial_duals(w, lay, self.layout.stages, slot, states, A, b)

    def solve(self, state, previous_input, reference, A, b, h, m, warm) -> Solution:
        # b (K, N_CBF + 1, S) as the column-major (K S, N_CBF + 1) parameter: step by step.
        p = np.concatenate([state, previous_input, reference.ravel(),
                            A.reshape(-1, 2).ravel(order='F'), b.transpose(1, 0, 2).ravel(), h.ravel(), m.ravel()])
        self._in['p'][:], self._in['x0'][:], self._in['lam_g0'][:], self._in['lam_x0'][:] = p, *warm
        start = time.perf_counter()
        self._run()
        elapsed = time.perf_counter() - start
        # The stats are held until the next solve's replace them: their keys are interned strings
        # which, dropped, leave the interpreter's table of interned strings, to go back in at the
        # next solve. That churn reallocates the table every few hundred solves, at a size set by
        # whatever else is interned then: a step of 0.9 to 3.7 MB of resident memory at a chance time.
        self._stats = stats = self._buffer.stats()
        w = self._out['x'].copy()
        lay = self.layout.index
        success, status = bool(stats.get('success', False)), str(stats.get('return_status', 'unknown'))
        if not success and self._feasible(w, p):
            # fatrop often stops short of its dual tolerance on a point that is feasible to 1e-9
            # and within 0.01 % of the optimal cost (measured against IPOPT on the same data).
            success, status = True, f'{FEASIBLE_STATUS} ({status})'
        return Solution(states=w[lay['x']][:, :4], inputs=w[lay['u']], success=success, status=status,
                        iterations=int(stats.get('iter_count', -1)), solve_time=elapsed, w=w,
                        lam_g=self._out['lam_g'].copy(), lam_x=self._out['lam_x'].copy(), problem=self)


    def _feasible(self, w: np.ndarray, p: np.ndarray) -> bool:
        tol = self.params.feasible_tolerance
        if tol <= 0 or not np.all(np.isfinite(w)):
            return False
        g = np.asarray(self._constraints(w, p)).ravel()
        return bool(np.all(np.isfinite(g)) and np.all(g >= self.lbg - tol) and np.all(g <= self.ubg + tol)
                    and np.all(w >= self.lbw - tol) and np.all(w <= self.ubw + tol))


def _shifted(n: int) -> np.ndarray:
    """Stage positions one ahead, the last repeated."""
    return np.minimum(np.arange(n) + 1, n - 1)
