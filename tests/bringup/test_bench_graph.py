"""`nmpcb bench graph --quick`: a scenario in the real-time graph, every figure reported."""
import json
import math
import signal
import subprocess
import sys
import time
import uuid

import pytest

from nmpcb_bringup.launcher import ros_environment
from nmpcb_bringup.procstat import RUN_TAG, processes_tagged

NODES = {'ackermann_sim', 'scan_to_polygons', 'neural_dubins_planner', 'mpc_controller', 'mcap_recorder'}


@pytest.mark.slow
def test_the_quick_graph_bench_drives_its_scenario_and_reports_every_figure(tmp_path):
    out = tmp_path / 'graph.json'
    run = subprocess.run([sys.executable, '-m', 'nmpcb_bringup.cli', 'bench', 'graph', '--quick', '--json', str(out)],
                         env=ros_environment(), capture_output=True, text=True, timeout=400)
    assert run.returncode == 0, run.stderr[-3000:]
    rows = json.loads(out.read_text())
    assert [r['scenario'] for r in rows] == ['square']
    for row in rows:
        assert row['bench'] == 'graph' and row['runs'] == 1
        assert row['success_rate'] == 1.0 and row['collisions'] == 0, row['failed_runs']
        for key in ('time_to_goal_s', 'min_clearance_m', 'latency_median_ms', 'latency_p99_ms', 'latency_max_ms'):
            assert isinstance(row[key], float) and math.isfinite(row[key]) and row[key] > 0, key
        assert row['latency_median_ms'] <= row['latency_p99_ms'] <= row['latency_max_ms']
        assert isinstance(row['watchdog_stops'], int) and isinstance(row['missed_cycles'], int)
        assert set(row['cpu_ms_per_cycle']) == NODES == set(row['peak_rss_mb'])
        assert all(math.isfinite(v) and v > 0 for v in row['cpu_ms_per_cycle'].values())
        assert all(math.isfinite(v) and v > 10 for v in row['peak_rss_mb'].values())
    assert '| neural_dubins + mdd1 | square |' in run.stdout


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
