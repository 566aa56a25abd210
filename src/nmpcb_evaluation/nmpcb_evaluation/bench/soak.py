"""`nmpcb bench soak --minutes M`: one long-running graph driving seeded scenarios back to back.

The graph is the one the robot runs (perception, planner, controller, recorder) beside the
simulator. The nodes are started once and never restarted; the sim loads each new scenario on
`sim/load_scenario`, family after family (the scenarios of `bench tables` and `bench graph`).
Reported: success over the scenarios driven, collisions, the least clearance, the controller's
fallbacks, nodes that died, every node's resident memory over time (it must stay flat, as rows
and a PNG), the processes of the run still alive after the stop, and whether the bag reads.
"""
from __future__ import annotations

import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Dict, List, Optional

from std_msgs.msg import String

from nmpcb_bringup.demo import END_STATES, StatusMonitor
from nmpcb_bringup.graph import GraphChoice, build_graph
from nmpcb_bringup.launcher import ProcessGroup, crashed, ros_environment
from nmpcb_bringup.procstat import RUN_TAG, processes_tagged, resident_mb
from nmpcb_common.config import config_path
from nmpcb_common.node import LATEST_QOS
from nmpcb_evaluation.bench.stops import ORPHAN_WAIT_S, read_bag
from nmpcb_evaluation.bench.tables import scenario_of
from nmpcb_sim.generators import STATIC_FAMILIES

SAMPLE_PERIOD_S = 10.0
STARTUP_S = 30.0
LOAD_S = 10.0
# The sim reports its least clearance with its diagnostics (2 Hz): the report after the end.
FINAL_REPORT_S = 2.0
# Growth is judged from this time on: before it, nodes still build what they keep (the
# controller's OCP per slot count, the planner's torch caches).
WARM_UP_S = 300.0
# Resident memory that grows by more than this after the warm-up counts as a leak [MiB].
FLAT_MB = 2.0
# --quick: two scenarios (one reset between them), within a minute at most.
QUICK_SCENARIOS, QUICK_MINUTES = 2, 1.0


def soak_family(i: int) -> str:
    """Return the family of the soak's i-th scenario: every static family in turn (walkers are for benches)."""
    return list(STATIC_FAMILIES)[i % len(STATIC_FAMILIES)]


def soak_scenario(i: int, config: str):
    """Return the i-th scenario of the soak: every static family in turn, each seed once."""
    return scenario_of(soak_family(i), i // len(STATIC_FAMILIES), config)


def run_soak(minutes: float, out_dir: Path, config: str = 'sim_paper', scenarios: Optional[int] = None) -> List[dict]:
    """Drive scenario after scenario for `minutes`, or until `scenarios` of them have ended."""
    out_dir.mkdir(parents=True, exist_ok=True)
    scenario_dir = Path(tempfile.mkdtemp(prefix='nmpcb-soak-'))
    first = soak_scenario(0, config)
    first.dump(scenario_dir / f'{first.name}.yaml')
    # A bag of its own per soak: the recorder never writes into an earlier run's folder.
    bag = out_dir / time.strftime('bag_%Y%m%d-%H%M%S')
    choice = GraphChoice(config=config_path(config), record_dir=bag,
                         sim_parameters={'scenario': str(scenario_dir / f'{first.name}.yaml')})
    tag = uuid.uuid4().hex
    env = {**ros_environment(), RUN_TAG: tag}
    monitor = StatusMonitor(int(env['ROS_DOMAIN_ID']))
    loader = monitor.node.create_publisher(String, 'sim/load_scenario', LATEST_QOS)
    outcomes: List[dict] = []
    memory: List[dict] = []
    deadline = time.monotonic() + 60.0 * minutes
    with ProcessGroup(env, output=open(out_dir / 'soak.log', 'w')) as group:
        for spec in build_graph(choice, with_sim=True):
            group.start(spec)
        started = time.monotonic()
        last_sample = -SAMPLE_PERIOD_S

        def sample_memory():
            nonlocal last_sample
            if time.monotonic() - last_sample >= SAMPLE_PERIOD_S:
                last_sample = time.monotonic()
                memory.append({'t_s': last_sample - started,
                               **{n: resident_mb(p.pid) for n, p in group.processes.items()}})
            return False

        if not group.wait(lambda: monitor.status == 'running', timeout=STARTUP_S):
            raise RuntimeError(f'the graph did not start (status {monitor.status}, dead: {group.dead()})')
        i = 0
        scenario = first
        while time.monotonic() < deadline and not group.dead() and (scenarios is None or i < scenarios):
            begun = time.monotonic()
            if i:
                scenario = soak_scenario(i, config)
                path = scenario_dir / f'{scenario.name}.yaml'
                scenario.dump(path)
                loaded_at = monitor.status_count
                loader.publish(String(data=str(path)))
                group.wait(lambda: monitor.status_count > loaded_at and monitor.status == 'running'
                           or sample_memory(), timeout=LOAD_S)
            group.wait(lambda: sample_memory() or (monitor.status in END_STATES),
                       timeout=scenario.time_limit + LOAD_S)
            reports = monitor.sim_values_count
            group.wait(lambda: monitor.sim_values_count > reports, timeout=FINAL_REPORT_S)
            outcomes.append({'scenario': scenario.name, 'family': soak_family(i),
                             'outcome': monitor.status, 'wall_s': time.monotonic() - begun,
                             'min_clearance_m': monitor.sim_number('min_clearance_m')})
            print(f'\rsoak: {len(outcomes)} scenarios, {sum(o["outcome"] == "goal_reached" for o in outcomes)} '
                  f'reached, {(deadline - time.monotonic()) / 60:.1f} min left', end='', file=sys.stderr)
            i += 1
        print(file=sys.stderr)
        fallbacks = monitor.controller_fallbacks()
        died = sorted(group.dead())
        codes = group.stop()
    monitor.close()
    time.sleep(ORPHAN_WAIT_S)
    orphans = processes_tagged(tag)
    _plot(memory, out_dir / 'soak_memory.png')
    clearances = [o['min_clearance_m'] for o in outcomes if o['min_clearance_m'] is not None]
    rows = [{'bench': 'soak', 'minutes': minutes, 'scenario': '+'.join(STATIC_FAMILIES), 'runs': len(outcomes),
             'success_rate': sum(o['outcome'] == 'goal_reached' for o in outcomes) / max(1, len(outcomes)),
             'collisions': sum(o['outcome'] == 'collision' for o in outcomes),
             'min_clearance_m': min(clearances) if clearances else None,
             'by_family': {f: f'{sum(o["outcome"] == "goal_reached" for o in outcomes if o["family"] == f)}/'
                              f'{sum(o["family"] == f for o in outcomes)}' for f in STATIC_FAMILIES},
             'fallbacks': fallbacks, 'nodes_died': died, 'crashed': crashed(codes),
             'orphans': list(orphans.values()), 'bag': read_bag(bag)}]
    for name in (n for n in memory[0] if n != 't_s') if memory else []:
        samples = [(m['t_s'], m[name]) for m in memory if m.get(name) is not None]
        if samples:
            series = [mb for _, mb in samples]
            warm = next((mb for t, mb in samples if t >= WARM_UP_S), series[-1])
            rows.append({'bench': 'soak', 'node': name, 'rss_start_mb': series[0], 'rss_end_mb': series[-1],
                         'rss_max_mb': max(series), 'rss_after_warm_up_mb': warm,
                         'rss_growth_after_warm_up_mb': series[-1] - warm,
                         'flat': series[-1] - warm < FLAT_MB,
                         'samples': len(series), 'rss_series': [[round(t, 1), mb] for t, mb in samples]})
    rows[0]['outcomes'] = outcomes
    return rows


def _plot(memory: List[Dict], path: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 4))
    names = [n for n in (memory[0] if memory else {}) if n != 't_s']
    for name in names:
        ax.plot([m['t_s'] / 60 for m in memory], [m[name] for m in memory], label=name)
    ax.set_xlabel('time [min]')
    ax.set_ylabel('resident memory [MiB]')
    ax.set_title('Resident memory of each node during the soak run')
    ax.legend(loc='best')
    fig.savefig(path, dpi=120, bbox_inches='tight')
    plt.close(fig)


def run_bench(quick: bool = False, minutes: float = 30.0, out_dir: Path = Path('runs/soak')) -> list:
    if quick:
        return run_soak(QUICK_MINUTES, out_dir, scenarios=QUICK_SCENARIOS)
    return run_soak(minutes, out_dir)
