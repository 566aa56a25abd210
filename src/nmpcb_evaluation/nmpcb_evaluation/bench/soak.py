"""`nmpcb bench soak --minutes M`: one long-running graph driving seeded scenarios back to back.

The nodes are started once and never restarted; the sim loads each new scenario on
`sim/load_scenario`. Reported: success over the scenarios driven, the controller's fallbacks,
and every node's resident memory over time (it must stay flat), as rows and a PNG.
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path
from typing import Dict, List

from std_msgs.msg import String

from nmpcb_bringup.demo import END_STATES, StatusMonitor
from nmpcb_bringup.graph import GraphChoice, build_graph
from nmpcb_bringup.launcher import ProcessGroup, crashed, ros_environment
from nmpcb_bringup.procstat import resident_mb
from nmpcb_common.config import config_path
from nmpcb_common.node import LATEST_QOS
from nmpcb_sim.generators import make_scenario

SAMPLE_PERIOD_S = 10.0
STARTUP_S = 30.0
# Growth is judged from this time on: before it, nodes still build what they keep (the
# controller's OCP per slot count, the planner's torch caches).
WARM_UP_S = 300.0
KINDS = ('square', 'line')


def run_soak(minutes: float, out_dir: Path, config: str = 'sim_paper') -> List[dict]:
    out_dir.mkdir(parents=True, exist_ok=True)
    scenario_dir = Path(tempfile.mkdtemp(prefix='nmpcb-soak-'))
    first = make_scenario('square', 0)
    first.dump(scenario_dir / 'first.yaml')
    choice = GraphChoice(config=config_path(config), sim_parameters={'scenario': str(scenario_dir / 'first.yaml')})
    env = ros_environment()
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
        while time.monotonic() < deadline and not group.dead():
            scenario = make_scenario(KINDS[i % 2], i // 2)
            path = scenario_dir / f'{scenario.name}.yaml'
            scenario.dump(path)
            loaded_at = monitor.status_count
            loader.publish(String(data=str(path)))
            begun = time.monotonic()
            group.wait(lambda: monitor.status_count > loaded_at and monitor.status == 'running'
                       or sample_memory(), timeout=10.0)
            group.wait(lambda: sample_memory() or (monitor.status in END_STATES),
                       timeout=scenario.time_limit + 10.0)
            outcomes.append({'scenario': scenario.name, 'outcome': monitor.status,
                             'wall_s': time.monotonic() - begun})
            print(f'\rsoak: {len(outcomes)} scenarios, {sum(o["outcome"] == "goal_reached" for o in outcomes)} '
                  f'reached, {(deadline - time.monotonic()) / 60:.1f} min left', end='', file=sys.stderr)
            i += 1
        print(file=sys.stderr)
        fallbacks = monitor.controller_fallbacks()
        codes = group.stop()
    monitor.close()
    _plot(memory, out_dir / 'soak_memory.png')
    rows = [{'bench': 'soak', 'minutes': minutes, 'scenario': 'square+line', 'runs': len(outcomes),
             'success_rate': sum(o['outcome'] == 'goal_reached' for o in outcomes) / max(1, len(outcomes)),
             'collisions': sum(o['outcome'] == 'collision' for o in outcomes),
             'fallbacks': fallbacks, 'crashed': crashed(codes)}]
    for name in (n for n in memory[0] if n != 't_s') if memory else []:
        samples = [(m['t_s'], m[name]) for m in memory if m.get(name) is not None]
        if samples:
            series = [mb for _, mb in samples]
            warm = next((mb for t, mb in samples if t >= WARM_UP_S), series[-1])
            rows.append({'bench': 'soak', 'node': name, 'rss_start_mb': series[0], 'rss_end_mb': series[-1],
                         'rss_max_mb': max(series), 'rss_after_warm_up_mb': warm,
                         'rss_growth_after_warm_up_mb': series[-1] - warm,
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
    return run_soak(1.0 if quick else minutes, out_dir)
