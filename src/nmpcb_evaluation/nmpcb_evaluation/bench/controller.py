"""`nmpcb bench controller`: each formulation x solver in closed loop, and step time.

The closed loop is on seeded square and line scenarios at paper scale (obstacle-unaware Dubins
reference); the step time is against the number of obstacles in the OCP.

Times are of the whole controller step (obstacle selection, warm start, solve, checks), one
thread per worker process; `ratio_to_ipopt_default` compares medians over the same scenarios.

`--compare` is the side-by-side solver comparison of docs/controller.md: every configuration one
after another in this one process on the same seeded square scenarios with the Neural Dubins
reference (the paper's pairing), so that they all see the same machine load; run it pinned to one
core: `OMP_NUM_THREADS=1 taskset -c 1 python -m nmpcb_evaluation.bench.controller --compare`.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Dict, List, Optional, Tuple

import numpy as np

from nmpcb_common.geometry import Circle
from nmpcb_common.scenario import Scenario
from nmpcb_common.vehicle import VehicleParams
from nmpcb_controller.controller import MpcController
from nmpcb_controller.ocp import MpcParams
from nmpcb_evaluation.bench.jobs import run_jobs
from nmpcb_evaluation.bench.tables import Setup, make_planner
from nmpcb_evaluation.bench.timing import millisecond_stats
from nmpcb_evaluation.closed_loop import run_closed_loop
from nmpcb_sim.generators import generate_line, generate_square

FULL_CONFIGS = [('mdd1', 'ipopt_default'), ('mdd1', 'ipopt'), ('mdd1', 'ipopt_jit'), ('mdd1', 'fatrop'),
                ('mdd1', 'fatrop_jit'), ('mdd2', 'ipopt_default'), ('mdd2', 'fatrop_jit'),
                ('mpc_dcbf', 'ipopt_default'), ('mpc_dcbf', 'ipopt')]
QUICK_CONFIGS = [('mdd1', 'ipopt_default'), ('mdd1', 'fatrop_jit')]
OBSTACLE_COUNTS = (1, 3, 6, 9, 12)
# Step time against obstacle count: solvers that need no compiler (a 12-slot OCP takes gcc minutes).
CROWD_SOLVERS = ('ipopt_default', 'fatrop')
GENERATORS = {'square': generate_square, 'line': generate_line}

_controllers: Dict[tuple, MpcController] = {}


def _controller(formulation: str, solver: str, max_obstacles: int = None) -> MpcController:
    key = (formulation, solver, max_obstacles)
    if key not in _controllers:
        extra = {} if max_obstacles is None else {'max_obstacles': max_obstacles}
        _controllers[key] = MpcController(MpcParams(formulation=formulation, solver=solver, **extra),
                                          VehicleParams())
    return _controllers[key]


def _closed_loop_job(job: Tuple[str, str, str, int]) -> dict:
    formulation, solver, kind, seed = job
    vehicle = VehicleParams()
    controller = _controller(formulation, solver)
    record = run_closed_loop(GENERATORS[kind](seed), vehicle, controller, make_planner('dubins', Setup.of('sim_paper')))
    return {'controller': formulation, 'solver': solver, 'scenario': kind, 'seed': seed,
            'outcome': record.outcome, 'success': record.success,
            'step_ms': record.controller_ms, 'planner_ms': record.planner_ms,
            'solve_ms': record.solve_ms, 'iterations': record.iterations, 'failures': record.failures,
            'unconverged': record.unconverged,
            'fallbacks': sum(v for k, v in record.fallbacks.items() if k != 'brake'),
            'min_clearance_m': record.min_clearance,
            'collision': record.outcome == 'collision'}


def _crowd(count: int) -> Scenario:
    """Return a straight drive past `count` small circles 1.5 m apart on alternating sides.

    They are 2.9 m clear of the centreline: off the path, and all of them inside the inclusion
    radius mid-way.
    """
    obstacles = [Circle([12.0 + 1.5 * i, 3.5 if i % 2 else -3.5], 0.6) for i in range(count)]
    return Scenario(name=f'crowd_{count}', start=np.array([0.0, 0.0, 0.0]),
                    goal=np.array([10.0 + 1.4 * count + 15.0, 0.0, 0.0]), obstacles=obstacles,
                    bounds=np.array([-10.0, -20.0, 80.0, 20.0]), time_limit=30.0)


def _crowd_job(job: Tuple[str, str, int]) -> dict:
    formulation, solver, count = job
    vehicle = VehicleParams()
    controller = _controller(formulation, solver, max_obstacles=count)
    record = run_closed_loop(_crowd(count), vehicle, controller, make_planner('dubins', Setup.of('sim_paper')))
    full = [ms for ms, n in zip(record.controller_ms, record.obstacles) if n == count]
    return {'controller': formulation, 'solver': solver, 'obstacles': count, 'step_ms': full,
            'outcome': record.outcome, 'failures': record.failures,
            'min_clearance_m': record.min_clearance}


def _warm_caches(configs) -> None:
    """Compile the jit variants once in this process so that workers find them cached."""
    for formulation, solver in configs:
        if solver.endswith('_jit'):
            _controller(formulation, solver)
    _controllers.clear()


def run_bench(quick: bool = False, scenarios: int = 20, processes: Optional[int] = None,
              journal: Optional[str] = None) -> List[dict]:
    configs = QUICK_CONFIGS if quick else FULL_CONFIGS
    seeds = range(1 if quick else scenarios)
    counts = (1, 3, 6) if quick else OBSTACLE_COUNTS
    _warm_caches(configs)
    jobs = [(f, s, kind, seed) for f, s in configs for kind in GENERATORS for seed in seeds]
    runs = run_jobs(jobs, _closed_loop_job, 'bench controller: closed loop', processes, journal)
    rows = []
    baseline: Dict[tuple, float] = {}
    for (f, s) in configs:
        for kind in GENERATORS:
            group = [r for r in runs if (r['controller'], r['solver'], r['scenario']) == (f, s, kind)]
            steps = [ms for r in group for ms in r['step_ms']]
            ok = [r for r in group if r['success']]
            row = {'bench': 'controller', 'controller': f, 'solver': s, 'planner': 'dubins',
                   'scenario': kind, **millisecond_stats(steps),
                   'mean_max_ms': float(np.mean([max(r['step_ms']) for r in ok])) if ok else float('nan'),
                   'controller_ms': float(np.mean([np.mean(r['step_ms']) for r in ok])) if ok else float('nan'),
                   'planner_ms': float(np.mean([np.mean(r['planner_ms']) for r in ok])) if ok else float('nan'),
                   'iterations_median': float(np.median([i for r in group for i in r['iterations']])),
                   'success_rate': len(ok) / len(group),
                   'collisions': sum(r['collision'] for r in group),
                   'min_clearance_m': float(min(r['min_clearance_m'] for r in group)),
                   'failures': sum(r['failures'] for r in group),
                   'unconverged': sum(r['unconverged'] for r in group),
                   'fallbacks': sum(r['fallbacks'] for r in group), 'runs': len(group)}
            row.update({f'solve_{k}': v
                        for k, v in millisecond_stats([ms for r in group for ms in r['solve_ms']]).items()})
            if s == 'ipopt_default':
                baseline[(f, kind)] = row['median_ms']
            rows.append(row)
    for row in rows:
        base = baseline.get((row['controller'], row['scenario']))
        row['ratio_to_ipopt_default'] = base / row['median_ms'] if base else float('nan')
    crowd_jobs = [('mdd1', s, n) for s in CROWD_SOLVERS for n in counts]
    for r in sorted(run_jobs(crowd_jobs, _crowd_job, 'bench controller: obstacles in range', processes, journal),
                    key=lambda r: (r['solver'], r['obstacles'])):
        rows.append({'bench': 'controller', 'controller': r['controller'], 'solver': r['solver'],
                     'planner': 'dubins', 'scenario': 'crowd', 'obstacles': r['obstacles'],
                     **millisecond_stats(r['step_ms']), 'failures': r['failures'],
                     'min_clearance_m': r['min_clearance_m'], 'success_rate': float(r['outcome'] == 'goal_reached'),
                     'runs': 1})
    return rows


# (label, formulation, solver, overrides of MpcParams) of the side-by-side comparison.
COMPARE_CONFIGS = [
    ('mdd1 ipopt_default', 'mdd1', 'ipopt_default', {}),
    ('mdd1 ipopt', 'mdd1', 'ipopt', {}),
    ('mdd1 ipopt_jit', 'mdd1', 'ipopt_jit', {}),
    ('mdd1 fatrop', 'mdd1', 'fatrop', {}),
    ('mdd1 fatrop_jit', 'mdd1', 'fatrop_jit', {}),
    ('mdd1 fatrop_jit cover 0.3 m wider', 'mdd1', 'fatrop_jit', {'cover_tolerance': 0.3}),
    ('mdd1 fatrop_jit 4 facets', 'mdd1', 'fatrop_jit', {'facets_per_obstacle': 4}),
    ('mdd2 ipopt_default', 'mdd2', 'ipopt_default', {}),
    ('mdd2 fatrop_jit', 'mdd2', 'fatrop_jit', {}),
    ('mpc_dcbf ipopt_default', 'mpc_dcbf', 'ipopt_default', {}),
]


def compare(seeds: int = 3, planner: str = 'neural_dubins', labels: Optional[List[str]] = None,
            command_delay: float = 0.0) -> List[dict]:
    """One row per configuration of COMPARE_CONFIGS.

    Each row holds step-time statistics over all steps of `seeds` square scenarios, outcomes,
    failures (steps whose solve was not used) by reason.
    """
    vehicle = VehicleParams()
    rows = []
    for label, formulation, solver, extra in COMPARE_CONFIGS:
        if labels and label not in labels:
            continue
        controller = MpcController(MpcParams(formulation=formulation, solver=solver, **extra), vehicle)
        reference = make_planner(planner, Setup.of('sim_paper'))
        records = [run_closed_loop(generate_square(seed), vehicle, controller, reference, command_delay=command_delay)
                   for seed in range(seeds)]
        steps = [ms for r in records for ms in r.controller_ms]
        solves = [ms for r in records for ms in r.solve_ms]
        reasons: Dict[str, int] = {}
        for r in records:
            for reason, n in r.fallbacks.items():
                reasons[reason] = reasons.get(reason, 0) + n
        rows.append({'bench': 'controller_compare', 'config': label, 'controller': formulation, 'solver': solver,
                     'planner': planner, 'scenario': 'square', **millisecond_stats(steps),
                     **{f'solve_{k}': v for k, v in millisecond_stats(solves).items()},
                     'success_rate': float(np.mean([r.success for r in records])),
                     'collisions': sum(r.outcome == 'collision' for r in records),
                     'min_clearance_m': float(min(r.min_clearance for r in records)),
                     'failures': sum(r.failures for r in records), 'fallbacks': reasons,
                     'unconverged': sum(r.unconverged for r in records),
                     'runs': len(records)})
        print(f"{label}: median {rows[-1]['median_ms']:.2f} ms, max {rows[-1]['max_ms']:.1f} ms, "
              f"success {rows[-1]['success_rate']:.2f}, failures {rows[-1]['failures']}", file=sys.stderr, flush=True)
    base = next((r['median_ms'] for r in rows if r['config'] == 'mdd1 ipopt_default'), None)
    for row in rows:
        row['speedup_vs_ipopt_default'] = base / row['median_ms'] if base else float('nan')
    return rows


def compare_markdown(rows: List[dict]) -> str:
    out = ['| configuration | step median / p95 / max ms | solve median / p95 / max ms | × ipopt_default | success | '
           'collisions | min clearance m | failures (by reason) | used unconverged |',
           '|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        why = ', '.join(f'{k} {v}' for k, v in sorted(r['fallbacks'].items()) if k != 'brake') or '-'
        out.append(f"| {r['config']} | {r['median_ms']:.2f} / {r['p95_ms']:.2f} / {r['max_ms']:.1f} | "
                   f"{r['solve_median_ms']:.2f} / {r['solve_p95_ms']:.2f} / {r['solve_max_ms']:.1f} | "
                   f"{r['speedup_vs_ipopt_default']:.1f} | {r['success_rate']:.2f} | "
                   f"{r['collisions']} | {r['min_clearance_m']:.2f} | {r['failures']} ({why}) | {r['unconverged']} |")
    return '\n'.join(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='python -m nmpcb_evaluation.bench.controller', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--compare', action='store_true', help='side-by-side solver comparison in this process')
    parser.add_argument('--seeds', type=int, default=3, help='--compare: square scenarios (seeds 0..n-1)')
    parser.add_argument('--planner', default='neural_dubins', choices=['neural_dubins', 'dubins'])
    parser.add_argument('--config', action='append', help='--compare: only these labels (repeatable)')
    parser.add_argument('--command-delay', type=float, default=0.0, help='--compare: s from measurement to command')
    parser.add_argument('--quick', action='store_true')
    parser.add_argument('--json', help='write the rows to this file')
    args = parser.parse_args(argv)
    if args.compare:
        load = os.getloadavg()
        rows = compare(args.seeds, args.planner, args.config, args.command_delay)
        after = os.getloadavg()
        print(compare_markdown(rows))
        print(f'\nload average (1/5/15 min) before {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}, '
              f'after {after[0]:.2f} {after[1]:.2f} {after[2]:.2f}')
    else:
        rows = run_bench(quick=args.quick)
        for row in rows:
            print(json.dumps(row))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
