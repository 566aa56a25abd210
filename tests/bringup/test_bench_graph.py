"""`nmpcb bench graph`: stopped by a signal, it stops its graph and journals no half-run.

A graph run to its end, with every figure the bench reports, is in test_cluster.py (on a worker).
"""
import signal
import subprocess
import sys
import time
import uuid

import pytest

from nmpcb_bringup.launcher import ros_environment
from nmpcb_bringup.procstat import RUN_TAG, processes_tagged


@pytest.mark.slow
def test_sigterm_stops_the_bench_and_its_graph_and_journals_no_interrupted_run(tmp_path):
    tag = uuid.uuid4().hex
    journal = tmp_path / 'runs.jsonl'
    bench = subprocess.Popen([sys.executable, '-m', 'nmpcb_bringup.cli', 'bench', 'graph', '--quick',
                              '--journal', str(journal)], env={**ros_environment(), RUN_TAG: tag},
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not any('mpc_controller' in c for c in processes_tagged(tag).values()) and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(3.0)          # the graph is up and running its first scenario
    bench.send_signal(signal.SIGTERM)
    _, stderr = bench.communicate(timeout=30)
    assert bench.returncode == 130, stderr[-2000:]
    assert 'interrupted' in stderr and str(journal) in stderr
    time.sleep(3.0)
    assert processes_tagged(tag) == {}
    assert not journal.exists() or journal.read_text() == ''


def _fake_graph(outcome: str):
    """Stand in for run_scenario: write what a run leaves in its folder and end in `outcome`."""
    def run_scenario(run):
        (run.out / 'bag').mkdir(parents=True)
        (run.out / 'bag' / 'bag_0.mcap').write_bytes(b'bag')
        (run.out / 'graph.log').write_text('[mpc_controller] the last words\n')
        return {'outcome': outcome, 'check': {'passed': True, 'failures': []}, 'time_to_goal_s': 20.0}
    return run_scenario


@pytest.mark.parametrize('outcome, kept', [('out_of_bounds', True), ('goal_reached', False)])
def test_keep_failed_keeps_the_folder_of_a_failed_run_only(tmp_path, monkeypatch, outcome, kept):
    from nmpcb_evaluation.bench import graph
    monkeypatch.setattr(graph, 'run_scenario', _fake_graph(outcome))
    row = graph._run(('neural_dubins', 'mdd1', 'square', 0, 'sim_paper', ()), keep_failed=str(tmp_path / 'failed'))
    assert row['success'] is not kept
    if kept:
        folder = tmp_path / 'failed' / row['kept_in']
        assert folder.name.startswith('neural_dubins+mdd1_square_0_none_')
        assert (folder / 'bag' / 'bag_0.mcap').read_bytes() == b'bag'
        assert 'the last words' in row['log_tail']
    else:
        assert row['kept_in'] is None and not (tmp_path / 'failed').exists()


def test_the_summary_takes_the_least_clearance_to_walkers_from_the_runs_that_had_them():
    from nmpcb_evaluation.bench import graph
    base = {'success': True, 'outcome': 'goal_reached', 'time_to_goal_s': 20.0, 'min_clearance_m': 0.4,
            'watchdog_stops': 0, 'missed_cycles': 0, 'latency_median_ms': 10.0, 'latency_p99_ms': 20.0,
            'latency_max_ms': 30.0, 'cpu_ms_per_cycle': {}, 'peak_rss_mb': {}}
    runs = [{**base, 'moving_min_clearance_m': 0.9}, {**base, 'moving_min_clearance_m': None},
            {**base, 'moving_min_clearance_m': 0.6, 'min_clearance_m': 0.5}]
    summary = graph.summarise(runs)
    assert summary['moving_min_clearance_m'] == 0.6 and summary['min_clearance_m'] == 0.4
    assert graph.summarise(runs[1:2])['moving_min_clearance_m'] is None


def test_the_runs_take_their_seeds_from_the_first_seed_on(monkeypatch):
    from nmpcb_evaluation.bench import graph
    monkeypatch.setattr(graph, 'run_scenario', _fake_graph('out_of_bounds'))
    [row] = graph.run_bench(scenarios=2, first_seed=7, families=['line'])
    assert row['first_seed'] == 7 and row['runs'] == 2
    assert [run['seed'] for run in row['failed_runs']] == [7, 8]


def test_a_negative_first_seed_is_refused(capsys):
    from nmpcb_bringup import cli
    with pytest.raises(SystemExit):
        cli.main(['bench', 'graph', '--first-seed', '-1'])
    assert 'a seed is a number from 0' in capsys.readouterr().err
