"""`nmpcb bench tables`: the paper's Tables I and II, ours beside theirs.

Each planner x controller pair runs in the in-process closed loop on the same seeded square
and line scenarios at paper scale (seeds from EVALUATION_SEED_BASE, never a training instance),
with the obstacles known to planner and controller as in the paper's simulation, or with
`perception` as the perception core makes them of simulated scans (sim_paper.yaml's LiDAR and
perception settings); with `profile` the simulator's perturbations (config/profiles/) over the
config's, as the graph's simulator gets them. Figures over successful runs, as the paper reports them: planner_ms and
controller_ms are per-step means, mean_max_ms is the mean over runs of the largest
planner + controller time of one step.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Callable, Dict, List, Optional

import numpy as np

from nmpcb_common.config import config_params, config_path, profile_path
from nmpcb_common.scenario import Scenario
from nmpcb_common.vehicle import VehicleParams
from nmpcb_controller import formulations
from nmpcb_controller.controller import MpcController
from nmpcb_controller.ocp import MpcParams
from nmpcb_evaluation.bench.jobs import run_jobs
from nmpcb_evaluation.closed_loop import SimulatedPerception, run_closed_loop
from nmpcb_perception.params import PerceptionParams
from nmpcb_planner.dataset import EVALUATION_SEED_BASE
from nmpcb_planner.planner import PlannerParams
from nmpcb_planner.rda import RdaParams, closed_loop_planner
from nmpcb_sim.generators import FAMILIES, GeneratorParams
from nmpcb_sim.lidar import LidarParams
from nmpcb_sim.perturbations import PerturbationParams
from nmpcb_sim.world import SimParams

# The paper's two families; `families` chooses others (nmpcb_sim.generators.FAMILIES).
PAPER_FAMILIES = ('square', 'line')
# (planner, controller): the paper's four rows and the obstacle-unaware baselines.
PAIRS = [('rda', 'mpc_dcbf'), ('rda', 'mdd1'), ('neural_dubins', 'mdd1'), ('neural_dubins', 'mdd2'),
         ('dubins', 'mdd1'), ('rda_dubins', 'mdd1')]
QUICK_PAIRS = [('neural_dubins', 'mdd1'), ('dubins', 'mdd1')]
# Paper, Tables I and II: success rate, planner ms, controller ms, max ms (None: not reported).
PAPER = {
    ('square', 'rda', 'mpc_dcbf'): (0.16, None, None, None),
    ('square', 'rda', 'mdd1'): (0.88, 54, 32, 167),
    ('square', 'neural_dubins', 'mdd1'): (0.86, 5, 33, 86),
    ('square', 'neural_dubins', 'mdd2'): (0.88, 5, 84, 181),
    ('line', 'rda', 'mpc_dcbf'): (0.12, None, None, None),
    ('line', 'rda', 'mdd1'): (0.76, 63, 44, 176),
    ('line', 'neural_dubins', 'mdd1'): (0.76, 5, 48, 92),
    ('line', 'neural_dubins', 'mdd2'): (0.80, 5, 93, 193),
}
NAMES = {'rda': 'RDA', 'rda_dubins': 'RDA on the Dubins reference', 'neural_dubins': 'Neural Dubins',
         'dubins': 'Dubins (obstacle-unaware)', 'mdd1': 'MDD-I', 'mdd2': 'MDD-II', 'mpc_dcbf': 'MPC-DCBF'}


@dataclass(frozen=True)
class Setup:
    """The car, its sim, planner and controller settings as one config file gives them (and a profile over it)."""

    vehicle: VehicleParams
    sim: SimParams
    planner: PlannerParams
    dubins: PlannerParams
    mpc: MpcParams
    lidar: LidarParams
    perception: PerceptionParams
    rda: RdaParams
    perturbation: PerturbationParams

    @classmethod
    @lru_cache(maxsize=None)
    def of(cls, config_name: str, profile_name: Optional[str] = None) -> 'Setup':
        """Read once per process: every run of a benchmark asks for it."""
        config = config_path(config_name)
        profile = profile_path(profile_name) if profile_name else None
        return cls(vehicle=config_params(config, VehicleParams, '/**', 'vehicle.'),
                   sim=config_params(config, SimParams, 'ackermann_sim', 'sim.', profile),
                   planner=config_params(config, PlannerParams, 'neural_dubins_planner', 'planner.'),
                   dubins=config_params(config, PlannerParams, 'dubins_planner', 'planner.'),
                   mpc=config_params(config, MpcParams, 'mpc_controller'),
                   lidar=config_params(config, LidarParams, 'ackermann_sim', 'lidar.', profile),
                   perception=config_params(config, PerceptionParams, 'scan_to_polygons'),
                   rda=config_params(config, RdaParams, 'rda_planner'),
                   perturbation=config_params(config, PerturbationParams, 'ackermann_sim', 'perturbation.', profile))


def make_planner(name: str, setup: Setup) -> Callable:
    """Return a planner for the closed loop, by its name in docs/design.md.

    It is the code its node runs, set as the config sets the node ('dubins': the dubins_planner
    node's planner, without the network); 'rda_dubins' is RDA on the Dubins reference instead of
    its global path.
    """
    vehicle = setup.vehicle
    if name in ('neural_dubins', 'dubins'):
        from nmpcb_planner.planner import NeuralDubinsPlanner
        return NeuralDubinsPlanner(setup.planner if name == 'neural_dubins' else setup.dubins, vehicle,
                                   use_network=name == 'neural_dubins')
    if name in ('rda', 'rda_dubins'):
        return closed_loop_planner(vehicle, replace(setup.rda, reference='global' if name == 'rda' else 'dubins'))
    raise ValueError(f'unknown planner {name!r}')


def scenario_of(kind: str, seed: int, config: str = 'sim_paper', scale: float = 1.0) -> Scenario:
    """Return the benchmarks' scenario `seed` of a family, for the car of `config`, at `scale`.

    Seeds start at EVALUATION_SEED_BASE: no run replays a training instance. The car's width
    and the controller's margin are the config's (what the gap family calls passable).
    """
    setup = Setup.of(config)
    params = GeneratorParams(scale=scale, footprint_width=setup.vehicle.width, margin=setup.mpc.clearance_margin,
                             car_speed=setup.planner.reference_speed)
    return FAMILIES[kind](EVALUATION_SEED_BASE + seed, params)


def planner_available(name: str) -> bool:
    try:
        make_planner(name, Setup.of('sim_paper'))
        return True
    except ImportError:
        return False


_cache: Dict[tuple, tuple] = {}


def with_profile(job: tuple, profile: Optional[str]) -> tuple:
    """Return the job with its profile last; without one it is the job as it always was.

    A journal keys its runs by job: one written before profiles existed still resumes.
    """
    return job + (profile,) if profile else job


def _run(job: tuple) -> dict:
    """One closed-loop run.

    `job` is (planner, controller, scenario kind, seed, perceived?, config, world scale of the
    scenario generators), then the profile where there is one (see `with_profile`).
    """
    planner_name, formulation, kind, seed, perceived, config, scale, *profiled = job
    profile = profiled[0] if profiled else None
    setup = Setup.of(config, profile)
    key = (planner_name, formulation, config)
    if key not in _cache:
        _cache[key] = (make_planner(planner_name, setup),
                       MpcController(replace(setup.mpc, **formulations.parameter_overrides(formulation)),
                                     setup.vehicle))
    planner, controller = _cache[key]
    scenario = scenario_of(kind, seed, config, scale)
    perception = (SimulatedPerception(setup.lidar, setup.perception, seed, setup.perturbation, setup.vehicle)
                  if perceived else None)
    record = run_closed_loop(scenario, setup.vehicle, controller, planner, sim_params=setup.sim,
                             perception=perception, perturbation=setup.perturbation)
    planner_ms = np.asarray(record.planner_ms)
    controller_ms = np.asarray(record.controller_ms)
    steps = min(len(planner_ms), len(controller_ms))
    return {'planner': planner_name, 'controller': formulation, 'scenario': kind, 'seed': seed,
            'obstacles': 'perceived' if perceived else 'known', 'config': config, 'scale': scale,
            'profile': profile, 'outcome': record.outcome, 'success': record.success,
            'time_to_goal_s': record.time if record.success else None,
            'planner_ms': float(planner_ms.mean()) if planner_ms.size else 0.0,
            'controller_ms': float(controller_ms.mean()) if controller_ms.size else 0.0,
            'max_step_ms': float((planner_ms[:steps] + controller_ms[:steps]).max()) if steps else 0.0,
            'min_clearance_m': record.min_clearance, 'moving_min_clearance_m': record.min_moving_clearance,
            'failures': record.failures,
            'fallbacks': sum(v for k, v in record.fallbacks.items() if k != 'brake')}


def summarise(runs: List[dict]) -> dict:
    ok = [r for r in runs if r['success']]
    return {'success_rate': len(ok) / len(runs) if runs else float('nan'),
            'planner_ms': float(np.mean([r['planner_ms'] for r in ok])) if ok else None,
            'controller_ms': float(np.mean([r['controller_ms'] for r in ok])) if ok else None,
            'mean_max_ms': float(np.mean([r['max_step_ms'] for r in ok])) if ok else None,
            'time_to_goal_s': float(np.mean([r['time_to_goal_s'] for r in ok])) if ok else None,
            'min_clearance_m': float(min(r['min_clearance_m'] for r in runs)),
            'collisions': sum(r['outcome'] == 'collision' for r in runs),
            'struck_while_stopped': sum(r['outcome'] == 'struck_while_stopped' for r in runs),
            'moving_min_clearance_m': min((r['moving_min_clearance_m'] for r in runs
                                           if r.get('moving_min_clearance_m') is not None), default=None),
            'failures': sum(r['failures'] for r in runs),
            'fallbacks': sum(r['fallbacks'] for r in runs),
            'runs': len(runs)}


def run_bench(quick: bool = False, scenarios: int = 50, first_seed: int = 0, perception: bool = False,
              journal: Optional[str] = None, config: str = 'sim_paper', scale: float = 1.0,
              pairs: Optional[List[str]] = None, families: Optional[List[str]] = None,
              profile: Optional[str] = None, cluster: Optional[str] = None) -> list:
    """Rows per pair and scenario kind, over `scenarios` seeds of each from `first_seed`.

    With `perception` the obstacles reach planner and controller through simulated scans and
    the perception core instead of being known; the car and every node's settings from
    `config`, the scenarios generated at `scale`; `pairs` as 'planner+controller' (default: all
    that exist, or the quick ones); `families` the scenario families (default: square and line);
    `profile` the simulator's perturbations (default: none, the kind car); `cluster` a Dask
    scheduler's address, whose workers run the jobs instead of this machine's cores.
    """
    kinds = list(families or PAPER_FAMILIES)
    unknown_families = [k for k in kinds if k not in FAMILIES]
    if unknown_families:
        raise ValueError(f'unknown family {unknown_families[0]!r}; families: {", ".join(FAMILIES)}')
    count = 3 if quick else scenarios
    chosen = [tuple(p.split('+')) for p in pairs] if pairs else (QUICK_PAIRS if quick else PAIRS)
    unknown = [p for p in chosen if p not in PAIRS]
    if unknown:
        raise ValueError(f"unknown pair {'+'.join(unknown[0])}; pairs: {', '.join('+'.join(p) for p in PAIRS)}")
    chosen = [p for p in chosen if planner_available(p[0])]
    jobs = [with_profile((planner, controller, kind, seed, perception, config, scale), profile)
            for planner, controller in chosen for kind in kinds
            for seed in range(first_seed, first_seed + count)]
    runs = run_jobs(jobs, _run, 'bench tables' + (' (perception)' if perception else ''), journal=journal,
                    cluster=cluster)
    pairs = chosen
    rows = []
    for planner, controller in pairs:
        for kind in kinds:
            subset = [r for r in runs if (r['planner'], r['controller'], r['scenario']) == (planner, controller, kind)]
            paper = PAPER.get((kind, planner, controller)) if (config, scale, profile) == ('sim_paper', 1.0, None) \
                else None
            rows.append({'bench': 'tables', 'obstacles': 'perceived' if perception else 'known',
                         'config': config, 'scale': scale, 'profile': profile, 'planner': planner,
                         'controller': controller,
                         'solver': replace(Setup.of(config).mpc, **formulations.parameter_overrides(controller)).solver,
                         'scenario': kind, 'first_seed': first_seed,
                         **summarise(subset),
                         'paper_success_rate': paper[0] if paper else None,
                         'paper_planner_ms': paper[1] if paper else None,
                         'paper_controller_ms': paper[2] if paper else None,
                         'paper_max_ms': paper[3] if paper else None})
    return rows


def _struck(row: dict) -> str:
    """Return the runs a walker ended by walking into the standing car, for the collisions cell ('' for none)."""
    return f" (+{row['struck_while_stopped']} struck while stopped)" if row.get('struck_while_stopped') else ''


TITLES = {'square': 'Table I: random square scenarios', 'line': 'Table II: random line scenarios'}


def markdown(rows: List[dict]) -> str:
    """Render Tables I and II in the paper's layout, ours (paper in parentheses); a table per other family."""
    def cell(value, paper, fmt):
        ours = '–' if value is None else fmt.format(value)
        return ours if paper is None else f'{ours} ({fmt.format(paper)})'
    out = []
    perceived = any(r.get('obstacles') == 'perceived' for r in rows)
    how = 'obstacles perceived through simulated scans' if perceived else 'obstacles known'
    profiles = sorted({r['profile'] for r in rows if r.get('profile')})
    if profiles:
        how += f", the simulator's profile {', '.join(profiles)}"
    for kind in dict.fromkeys(r['scenario'] for r in rows):
        title = TITLES.get(kind, f'{kind} scenarios')
        out += [f'**{title}**, {how} — ours (paper)', '',
                '| planner + controller | success rate | planner | controller | max | time to goal | collisions '
                '| min clearance | fallbacks |',
                '|---|---|---|---|---|---|---|---|---|']
        for r in (r for r in rows if r['scenario'] == kind):
            to_goal = '–' if r['time_to_goal_s'] is None else f"{r['time_to_goal_s']:.1f} s"
            out.append(f"| {NAMES[r['planner']]} + {NAMES[r['controller']]} "
                       f"| {cell(r['success_rate'], r['paper_success_rate'], '{:.2f}')} "
                       f"| {cell(r['planner_ms'], r['paper_planner_ms'], '{:.1f} ms')} "
                       f"| {cell(r['controller_ms'], r['paper_controller_ms'], '{:.1f} ms')} "
                       f"| {cell(r['mean_max_ms'], r['paper_max_ms'], '{:.1f} ms')} | {to_goal} "
                       f"| {r['collisions']}/{r['runs']}{_struck(r)} | {r['min_clearance_m']:.2f} m "
                       f"| {r['fallbacks']} |")
        out.append('')
    return '\n'.join(out)
