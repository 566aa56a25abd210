"""Sweeps on a Dask cluster: a scheduler and two workers on loopback, as docs/usage.md starts them on a lab's machines.

`bench tables` on the cluster gives what it gives here and resumes from its journal, `nmpcb
dataset` writes the same shards, a job's error comes back, and a graph run drives on a worker
and reports every figure of `bench graph`.
Whatever talks to the cluster runs in a process of its own: a Dask client leaves threads behind,
and a later fork of the test process (a local pool) could inherit a lock one of them held.
"""
import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from nmpcb_bringup import cli
from nmpcb_bringup.launcher import OWN_DOMAINS, own_domain, ros_environment
from nmpcb_common.config import config_path
from nmpcb_evaluation.bench import tables

# What differs from one run of a job to the next: the time it took.
TIMING_KEYS = {'planner_ms', 'controller_ms', 'max_step_ms'}
# The network's planner: torch in the workers.
SWEEP = ['--pairs', 'neural_dubins+mdd1', '--runs', '1']
GRAPH_NODES = {'ackermann_sim', 'scan_to_polygons', 'neural_dubins_planner', 'mpc_controller', 'mcap_recorder'}


@pytest.fixture(scope='module')
def cluster(tmp_path_factory):
    """Yield the address of a Dask scheduler on 127.0.0.1 with two one-thread worker processes."""
    folder = tmp_path_factory.mktemp('dask')
    address_file = folder / 'scheduler.json'
    env = {**ros_environment(), 'OMP_NUM_THREADS': '1'}
    started = []
    for role, options in (('scheduler', ['--port', '0', '--scheduler-file', str(address_file)]),
                          ('worker', ['--scheduler-file', str(address_file), '--nworkers', '2', '--nthreads', '1'])):
        log = open(folder / f'{role}.log', 'w')
        started.append(subprocess.Popen([sys.executable, '-m', 'dask', role, '--host', '127.0.0.1', '--no-dashboard',
                                         *options], env=env, stdout=log, stderr=subprocess.STDOUT,
                                        start_new_session=True, cwd=folder))
        deadline = time.monotonic() + 60
        while role == 'scheduler' and not address_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
    try:
        address = json.loads(address_file.read_text())['address']
        ready = _python(f'from distributed import Client\nClient({address!r}).wait_for_workers(2, timeout=90)')
        assert ready.returncode == 0, ready.stderr[-3000:]
        yield address
    finally:
        for proc in reversed(started):
            _stop(proc)


def _stop(proc: subprocess.Popen) -> None:
    for sig, wait in ((signal.SIGTERM, 15), (signal.SIGKILL, 5)):
        try:
            os.killpg(proc.pid, sig)
            proc.wait(wait)
            return
        except ProcessLookupError:
            return
        except subprocess.TimeoutExpired:
            continue


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-c', code], env=ros_environment(), capture_output=True, text=True,
                          timeout=300)


def _nmpcb(*args: str) -> subprocess.CompletedProcess:
    run = subprocess.run([sys.executable, '-m', 'nmpcb_bringup.cli', *args], env=ros_environment(),
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    return run


def _journal(path):
    return {entry['job']: {k: v for k, v in entry['result'].items() if k not in TIMING_KEYS}
            for entry in map(json.loads, path.read_text().splitlines())}


def _never_late(tmp_path) -> str:
    """Return the paper's config with a solve deadline no solve meets: a run is then the same on any load.

    A solve past the controller's wall-clock deadline is not used (a 'late' fallback), so on a
    busy machine the same job can drive another way.
    """
    text = config_path('sim_paper').read_text()
    assert '    deadline: 0.05 ' in text
    path = tmp_path / 'never_late.yaml'
    path.write_text(text.replace('    deadline: 0.05 ', '    deadline: 60.0 '))
    return str(path)


@pytest.mark.slow
def test_tables_on_the_cluster_match_the_local_run_and_resume_from_the_journal(cluster, tmp_path):
    local, remote, rows = tmp_path / 'local.jsonl', tmp_path / 'cluster.jsonl', tmp_path / 'rows.json'
    sweep = [*SWEEP, '--config', _never_late(tmp_path)]
    assert cli.main(['bench', 'tables', *sweep, '--journal', str(local)]) == 0
    _nmpcb('bench', 'tables', *sweep, '--journal', str(remote), '--cluster', cluster, '--json', str(rows))
    assert len(_journal(remote)) == 2 and _journal(remote) == _journal(local)
    first = json.loads(rows.read_text())
    assert [(r['scenario'], r['runs']) for r in first] == [(k, 1) for k in tables.PAPER_FAMILIES]

    # A rerun against the cluster takes every job from its journal.
    rerun = _nmpcb('bench', 'tables', *sweep, '--journal', str(remote), '--cluster', cluster, '--json', str(rows))
    assert '2 of 2 runs taken from' in rerun.stderr
    assert json.loads(rows.read_text()) == first and len(remote.read_text().splitlines()) == 2


def test_a_jobs_error_on_the_cluster_comes_back_with_it(cluster):
    failed = _python('from nmpcb_evaluation.bench import jobs, tables\n'
                     "jobs.run_jobs([('nope', 'mdd1', 'square', 0, False, 'sim_paper', 1.0)], tables._run, 'test', "
                     f'cluster={cluster!r})')
    assert failed.returncode == 1 and "ValueError: unknown planner 'nope'" in failed.stderr, failed.stderr[-3000:]


def test_the_dataset_made_on_the_cluster_is_the_local_one_written_here(cluster, tmp_path):
    size = ['--train', '4', '--test', '2', '--shard-size', '2']
    assert cli.main(['dataset', *size, '--out', str(tmp_path / 'local')]) == 0
    summary = json.loads(_nmpcb('dataset', *size, '--out', str(tmp_path / 'cluster'), '--cluster', cluster).stdout)
    assert summary['shards'] == 3 and summary['attempted'] == 6
    shards = sorted(p.relative_to(tmp_path / 'local') for p in (tmp_path / 'local').rglob('*.npz'))
    assert len(shards) == 3 and shards == sorted(p.relative_to(tmp_path / 'cluster')
                                                  for p in (tmp_path / 'cluster').rglob('*.npz'))
    for shard in shards:
        ours, theirs = np.load(tmp_path / 'local' / shard), np.load(tmp_path / 'cluster' / shard)
        for key in ('scenarios', 'lengths', 'trajectories'):
            assert np.array_equal(ours[key], theirs[key]), (shard, key)


def test_graph_runs_at_once_on_one_machine_hold_different_domains():
    with own_domain() as first, own_domain() as second:
        assert first != second and {first, second} <= set(OWN_DOMAINS)
        # Another process (another worker's graph) cannot take either.
        taken = _python('from nmpcb_bringup.launcher import own_domain\nwith own_domain() as d: print(d)')
        assert int(taken.stdout) not in (first, second), taken.stderr[-2000:]


@pytest.mark.slow
def test_a_graph_run_drives_on_a_cluster_worker_and_reports_every_figure(cluster, tmp_path):
    out = tmp_path / 'graph.json'
    run = _nmpcb('bench', 'graph', '--families', 'line', '--runs', '1', '--cluster', cluster, '--json', str(out))
    [row] = json.loads(out.read_text())
    assert row['bench'] == 'graph' and row['scenario'] == 'line' and row['runs'] == 1
    assert row['success_rate'] == 1.0 and row['collisions'] == 0, \
        [(r['outcome'], r['crashed'], r['log_tail']) for r in row['failed_runs']]
    for key in ('time_to_goal_s', 'min_clearance_m', 'latency_median_ms', 'latency_p99_ms', 'latency_max_ms'):
        assert isinstance(row[key], float) and math.isfinite(row[key]) and row[key] > 0, key
    assert row['latency_median_ms'] <= row['latency_p99_ms'] <= row['latency_max_ms']
    assert isinstance(row['watchdog_stops'], int) and isinstance(row['missed_cycles'], int)
    assert set(row['cpu_ms_per_cycle']) == GRAPH_NODES == set(row['peak_rss_mb'])
    assert all(math.isfinite(v) and v > 0 for v in row['cpu_ms_per_cycle'].values())
    assert all(math.isfinite(v) and v > 10 for v in row['peak_rss_mb'].values())
    assert '| neural_dubins + mdd1 | line |' in run.stdout
