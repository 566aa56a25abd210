"""`nmpcb bench graph`: the real-time graph over seeded scenarios, what the robot runs.

Each run starts the graph `nmpcb demo` starts (the same processes, parameter files and launcher:
simulator, perception, planner, controller, recorder), in real time on the wall clock, on a
ROS domain of its own, on a scenario of `bench tables` (the same families and seeds), waits for
an end state and stops it; no state survives from one run to the next. Per run: the outcome,
the time to the goal (from the first command), the least clearance of the true footprint, the
simulator's watchdog brakes, missed control cycles, scan-to-command latency (from the bag),
each node's CPU time per control cycle while the car drives, and its peak memory.

`--cores LIST` pins every node of the graph to those cores (an embedded-class CPU budget);
`--keep-failed DIR` keeps the folder of each run that did not succeed (bag, node logs, check,
summary) under DIR, on the machine that ran it, to read it afterwards with `nmpcb check`;
`--profile NAME` gives the simulator a profile's perturbations (config/profiles/); `--cluster
ADDRESS` runs the jobs on a Dask cluster's workers (bench/jobs.py), one graph per worker
process at a time, on loopback and on a domain no other graph of that machine holds.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from functools import partial
from pathlib import Path
from typing import List, Optional, Sequence

import numpy as np

from nmpcb_bringup.demo import GraphRun, run_scenario
from nmpcb_bringup.graph import GraphChoice
from nmpcb_bringup.launcher import own_domain
from nmpcb_common.config import config_path, profile_path
from nmpcb_evaluation.bench.jobs import run_jobs
from nmpcb_evaluation.bench.tables import scenario_of, with_profile
from nmpcb_sim.generators import FAMILIES, STATIC_FAMILIES

QUICK_JOBS = (('square', 0),)
DEFAULT_PAIR = ('neural_dubins', 'mdd1')
# The end of the nodes' output kept with a failed run [characters].
LOG_TAIL_CHARS = 3000
FAILED_RUN_KEYS = ('seed', 'outcome', 'check_failures', 'crashed', 'log_tail', 'kept_in')
# The robot's share of the graph: what perception, planner and controller cost together.
STACK = ('scan_to_polygons', 'neural_dubins_planner', 'dubins_planner', 'rda_planner', 'mpc_controller')


def _succeeded(summary: dict) -> bool:
    return (summary.get('outcome') == 'goal_reached' and (summary.get('check') or {}).get('passed', False)
            and not summary.get('crashed'))


def _run(job: tuple, keep_failed: Optional[str] = None) -> dict:
    """One graph run: (planner, controller, family, seed, config, cores), then the profile where there is one.

    With `keep_failed` (a folder), the run's folder is copied there when the run did not succeed.
    """
    planner, controller, family, seed, config, cores, *profiled = job
    profile = profiled[0] if profiled else None
    scenario = scenario_of(family, seed, config)
    # Whatever the shell that started a cluster's worker said: the domain is the run's own only on its machine.
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    with tempfile.TemporaryDirectory(prefix='nmpcb-bench-graph-') as tmp, own_domain() as domain:
        out = Path(tmp)
        choice = GraphChoice(config=config_path(config), planner=planner, controller=controller,
                             record_dir=out / 'bag', profile=profile_path(profile) if profile else None)
        summary = run_scenario(GraphRun(choice, scenario, out, domain_id=domain,
                                        cpus=tuple(cores) or None, quiet=True, plots=False))
        if summary.get('interrupted'):
            raise KeyboardInterrupt      # a run stopped by a signal is no result: the bench stops
        success = _succeeded(summary)
        log = out / 'graph.log'
        log_tail = log.read_text(errors='replace')[-LOG_TAIL_CHARS:] if log.exists() else ''
        kept_in = None
        if keep_failed and not success:
            # Process and domain tell apart the reruns of one job, and the runs of workers side by side.
            name = f"{planner}+{controller}_{family}_{seed}_{profile or 'none'}_{os.getpid()}_{domain}"
            kept = Path(keep_failed) / name
            shutil.copytree(out, kept, dirs_exist_ok=True)
            kept_in = str(kept.resolve())
    check = summary.get('check') or {}
    latency = check.get('scan_to_command_ms') or {}
    row = {'planner': planner, 'controller': controller, 'scenario': family, 'seed': seed, 'config': config,
            'profile': profile, 'cores': list(cores), 'outcome': summary.get('outcome'), 'success': success,
            'time_to_goal_s': summary.get('time_to_goal_s'), 'min_clearance_m': summary.get('min_clearance_m'),
            'moving_min_clearance_m': summary.get('moving_min_clearance_m'),
            'watchdog_stops': _count(summary.get('watchdog_stops')),
            'controller_active_after_s': summary.get('controller_active_after_s'),
            'missed_cycles': _count(check.get('missed_cycles')),
            'latency_median_ms': latency.get('median'), 'latency_p99_ms': latency.get('p99'),
            'latency_max_ms': latency.get('max'), 'cpu_ms_per_cycle': summary.get('cpu_ms_per_cycle', {}),
            'peak_rss_mb': summary.get('peak_rss_mb', {}), 'crashed': summary.get('crashed', {}),
            'check_failures': check.get('failures', []), 'kept_in': kept_in}
    # What the nodes said, where a run failed: the run's folder is gone with the run.
    row['log_tail'] = '' if success else log_tail
    return row


def _count(value) -> Optional[int]:
    return None if value is None else int(value)


def _mean(values) -> Optional[float]:
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def summarise(runs: List[dict]) -> dict:
    ok = [r for r in runs if r['success']]
    nodes = sorted({n for r in runs for n in r['cpu_ms_per_cycle']})
    clearances = [r['min_clearance_m'] for r in runs if r['min_clearance_m'] is not None]
    moving = [r['moving_min_clearance_m'] for r in runs if r.get('moving_min_clearance_m') is not None]
    return {'success_rate': len(ok) / len(runs) if runs else float('nan'),
            'collisions': sum(r['outcome'] == 'collision' for r in runs),
            'struck_while_stopped': sum(r['outcome'] == 'struck_while_stopped' for r in runs),
            'outcomes': {o: sum(r['outcome'] == o for r in runs) for o in sorted({str(r['outcome']) for r in runs})},
            'time_to_goal_s': _mean(r['time_to_goal_s'] for r in ok),
            'min_clearance_m': float(min(clearances)) if clearances else None,
            'moving_min_clearance_m': float(min(moving)) if moving else None,
            'watchdog_stops': sum(r['watchdog_stops'] or 0 for r in runs),
            'controller_active_after_s': _mean(r.get('controller_active_after_s') for r in runs),
            'missed_cycles': sum(r['missed_cycles'] or 0 for r in runs),
            'latency_median_ms': _mean(r['latency_median_ms'] for r in runs),
            'latency_p99_ms': max((r['latency_p99_ms'] for r in runs if r['latency_p99_ms'] is not None), default=None),
            'latency_max_ms': max((r['latency_max_ms'] for r in runs if r['latency_max_ms'] is not None), default=None),
            'cpu_ms_per_cycle': {n: _mean(r['cpu_ms_per_cycle'].get(n) for r in runs) for n in nodes},
            'peak_rss_mb': {n: max(r['peak_rss_mb'].get(n) or 0.0 for r in runs) for n in nodes},
            'runs': len(runs)}


def run_bench(quick: bool = False, scenarios: int = 50, first_seed: int = 0,
              families: Optional[Sequence[str]] = None, cores: Optional[Sequence[int]] = None,
              journal: Optional[str] = None, config: str = 'sim_paper', pairs: Optional[List[str]] = None,
              profile: Optional[str] = None, cluster: Optional[str] = None, keep_failed: Optional[str] = None) -> list:
    """Rows per pair and family, runs one after another (each graph has the machine to itself).

    `scenarios` seeds of each family from `first_seed`; `keep_failed`: a folder where each failed
    run's folder is kept (see `_run`).

    With `cluster` (a Dask scheduler's address) the runs go to its workers instead, as many at
    once as it has worker processes.
    """
    chosen = [tuple(p.split('+')) for p in pairs] if pairs else [DEFAULT_PAIR]
    if quick:
        cases = list(QUICK_JOBS)
    else:
        kinds = list(families or STATIC_FAMILIES)
        unknown = [k for k in kinds if k not in FAMILIES]
        if unknown:
            raise ValueError(f'unknown family {unknown[0]!r}; families: {", ".join(FAMILIES)}')
        cases = [(kind, seed) for seed in range(first_seed, first_seed + scenarios) for kind in kinds]
    cores = tuple(cores or ())
    jobs = [with_profile((planner, controller, kind, seed, config, cores), profile)
            for planner, controller in chosen for kind, seed in cases]
    runs = run_jobs(jobs, partial(_run, keep_failed=keep_failed), 'bench graph', processes=1, journal=journal,
                    cluster=cluster)
    rows = []
    for planner, controller in chosen:
        for kind in dict.fromkeys(k for k, _ in cases):
            subset = [r for r in runs if (r['planner'], r['controller'], r['scenario']) == (planner, controller, kind)]
            rows.append({'bench': 'graph', 'obstacles': 'perceived', 'config': config, 'profile': profile,
                         'planner': planner,
                         'controller': controller, 'scenario': kind, 'first_seed': first_seed, 'cores': list(cores),
                         **summarise(subset),
                         'failed_runs': [{k: r.get(k) for k in FAILED_RUN_KEYS} for r in subset if not r['success']]})
    return rows


def markdown(rows: List[dict]) -> str:
    """Render one line per pair and family: outcomes, timing in the graph, what each node costs."""
    def num(value, fmt):
        return '–' if value is None else fmt.format(value)
    out = ['| planner + controller | family | success | collisions | min clearance | time to goal | watchdog brakes '
           '| missed cycles | scan→command median / p99 / max | CPU-ms per 0.1 s: stack (perception, planner, '
           'controller) / sim / recorder |',
           '|---|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        cpu = r['cpu_ms_per_cycle']
        stack = [cpu[n] for n in STACK if cpu.get(n) is not None]
        parts = ', '.join(num(cpu.get(n), '{:.1f}') for n in STACK if n in cpu)
        out.append(f"| {r['planner']} + {r['controller']} | {r['scenario']} | {r['success_rate']:.2f} ({r['runs']}) "
                   f"| {r['collisions']} | {num(r['min_clearance_m'], '{:.2f} m')} "
                   f"| {num(r['time_to_goal_s'], '{:.1f} s')} "
                   f"| {r['watchdog_stops']} | {r['missed_cycles']} "
                   f"| {num(r['latency_median_ms'], '{:.0f}')} / {num(r['latency_p99_ms'], '{:.0f}')} / "
                   f"{num(r['latency_max_ms'], '{:.0f}')} ms "
                   f"| {num(sum(stack) if stack else None, '{:.1f}')} ({parts}) / "
                   f"{num(cpu.get('ackermann_sim'), '{:.1f}')} / {num(cpu.get('mcap_recorder'), '{:.1f}')} |")
    return '\n'.join(out)
