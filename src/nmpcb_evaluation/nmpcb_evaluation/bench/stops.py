"""`nmpcb bench stops --runs N`: start `nmpcb demo` and stop it at random, N times; hunt orphans.

Each cycle starts the demo as a user does (its own process, a ROS domain of its own), stops it
at a random moment (during start-up, while the car drives, or at the goal while the graph stops
and the recorder closes its bag) in one of four ways (SIGINT, SIGTERM or SIGKILL of the launcher,
SIGKILL of one node), and then checks that no process of the run is alive `ORPHAN_WAIT_S` after
the launcher has ended, and that the bag reads to its last message with rosbags, a reader
independent of ours. The processes of a run are found by a tag in their environment, which
every child inherits: an orphan adopted by init is found too.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

from nmpcb_bringup.demo import END_STATES, MOVING_SPEED, StatusMonitor
from nmpcb_bringup.launcher import own_domain, ros_environment
from nmpcb_bringup.procstat import RUN_TAG, processes_tagged
from nmpcb_evaluation.bench.jobs import run_jobs

MOMENTS = ('startup', 'driving', 'flushing')
METHODS = ('sigint', 'sigterm', 'sigkill_launcher', 'sigkill_node')
# SIGKILL gives no writer the chance to close its file: the recorder is not among the nodes killed.
KILLABLE_NODES = ('ackermann_sim', 'scan_to_polygons', 'neural_dubins_planner', 'mpc_controller')
ORPHAN_WAIT_S = 3.0
# How long each moment may take to come, and how far into it the signal falls [s].
STARTUP_DELAY_S = (0.3, 6.0)
DRIVING_DELAY_S = (0.0, 8.0)
FLUSHING_DELAY_S = (0.0, 2.0)
MOMENT_TIMEOUT_S = 120.0
# The launcher's own stop is bounded (SIGINT, SIGTERM and SIGKILL of the nodes: 9 s), and a
# killed node ends the run at once; past this, the launcher counts as hung.
LAUNCHER_EXIT_S = 40.0
# A killed launcher's children and its recorder's bag: tests/bringup/test_launcher.py.
# SIGINT and SIGTERM take one path in the launcher and the nodes (STOP_SIGNALS): --quick sends one of
# them while the bag flushes and kills a node at start-up; the full bench takes every way at every moment.
QUICK_CYCLES = (('sigint', 'flushing'), ('sigkill_node', 'startup'))


def cycle_plan(runs: int, seed: int) -> List[tuple]:
    """Every (method, moment) pair in turn, so that 12 cycles cover them all; each with its seed."""
    pairs = [(method, moment) for moment in MOMENTS for method in METHODS]
    return [(*pairs[i % len(pairs)], seed + i) for i in range(runs)]


def _node_pids(tag: str) -> Dict[str, int]:
    """Node name -> pid of the run's node processes (their command line names the node)."""
    pids = {}
    for pid, cmdline in processes_tagged(tag).items():
        for name in KILLABLE_NODES:
            if f'__node:={name}' in cmdline:
                pids[name] = pid
    return pids


def _await_moment(moment: str, monitor: StatusMonitor, launcher: subprocess.Popen) -> bool:
    """Wait until the moment has come (False: the launcher ended, or it never came)."""
    deadline = time.monotonic() + MOMENT_TIMEOUT_S
    while time.monotonic() < deadline and launcher.poll() is None:
        if moment == 'startup':
            return True
        speed = monitor.sim_number('speed_mps')
        if moment == 'driving' and speed is not None and abs(speed) > MOVING_SPEED:
            return True
        if moment == 'flushing' and monitor.status in END_STATES:
            return True
        time.sleep(0.05)
    return False


def read_bag(bag: Path) -> str:
    """'ok: N messages', 'none' (nothing recorded yet), or what failed."""
    if not bag.exists() or not any(bag.glob('*.mcap')):
        return 'none'
    from rosbags.highlevel import AnyReader
    try:
        with AnyReader([bag]) as reader:
            expected = sum(c.msgcount for c in reader.connections)
            count = sum(1 for _ in reader.messages())
    except Exception as err:      # whatever the reader trips on is the finding
        return f'unreadable: {type(err).__name__}: {err}'
    return f'ok: {count} messages' if count == expected else f'short: {count} of {expected} messages'


def _signal_launcher(method: str, launcher: subprocess.Popen, tag: str, rng: np.random.Generator) -> str:
    """Stop the run the chosen way; returns what was signalled."""
    if method == 'sigkill_node':
        nodes = _node_pids(tag)
        if nodes:
            name = sorted(nodes)[int(rng.integers(len(nodes)))]
            os.kill(nodes[name], signal.SIGKILL)
            return name
        method = 'sigkill_launcher'     # no node up yet: the launcher instead
    sig = {'sigint': signal.SIGINT, 'sigterm': signal.SIGTERM, 'sigkill_launcher': signal.SIGKILL}[method]
    launcher.send_signal(sig)
    return 'launcher'


def run_cycle(job: tuple) -> dict:
    """One start/stop cycle: (method, moment, seed), on a ROS domain of its own."""
    method, moment, seed = job
    rng = np.random.default_rng(seed)
    tag = uuid.uuid4().hex
    low, high = {'startup': STARTUP_DELAY_S, 'driving': DRIVING_DELAY_S, 'flushing': FLUSHING_DELAY_S}[moment]
    delay = float(rng.uniform(low, high))
    with tempfile.TemporaryDirectory(prefix='nmpcb-bench-stops-') as tmp, own_domain() as domain:
        out = Path(tmp)
        env = {**ros_environment(domain_id=domain), RUN_TAG: tag}
        monitor = StatusMonitor(domain)
        log = open(out / 'launcher.log', 'w')
        launcher = subprocess.Popen([sys.executable, '-m', 'nmpcb_bringup.cli', 'demo', '--out', str(out / 'run')],
                                    env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                    start_new_session=True)
        try:
            reached = _await_moment(moment, monitor, launcher)
            time.sleep(delay)
            status_at_signal = monitor.status
            signalled = _signal_launcher(method, launcher, tag, rng) if launcher.poll() is None else 'nothing'
            signalled_at = time.monotonic()
            try:
                launcher.wait(LAUNCHER_EXIT_S)
                hung = False
            except subprocess.TimeoutExpired:
                hung = True
                launcher.kill()
                launcher.wait()
            stop_s = time.monotonic() - signalled_at
            time.sleep(ORPHAN_WAIT_S)
            orphans = processes_tagged(tag)
            for pid in orphans:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        finally:
            if launcher.poll() is None:       # this bench was interrupted: its demo stops too
                launcher.terminate()
                launcher.wait(LAUNCHER_EXIT_S)
            monitor.close()
            log.close()
        bag = read_bag(out / 'run' / 'bag')
        tail = (out / 'launcher.log').read_text()[-1500:]
    ok = not orphans and not hung and (bag == 'none' or bag.startswith('ok'))
    return {'method': method, 'moment': moment, 'seed': seed, 'moment_reached': reached, 'delay_s': delay,
            'status_at_signal': status_at_signal, 'signalled': signalled, 'launcher_exit_code': launcher.returncode,
            'launcher_hung': hung, 'stop_s': stop_s, 'orphans': list(orphans.values()), 'bag': bag, 'ok': ok,
            'log_tail': '' if ok else tail}


def summarise(cycles: Sequence[dict]) -> dict:
    stops = [c['stop_s'] for c in cycles if c['signalled'] == 'launcher' and c['method'] != 'sigkill_launcher']
    return {'bench': 'stops', 'cycles': len(cycles), 'ok': sum(c['ok'] for c in cycles),
            'orphans': sum(len(c['orphans']) for c in cycles),
            'launchers_hung': sum(c['launcher_hung'] for c in cycles),
            'bags_read': sum(c['bag'].startswith('ok') for c in cycles),
            'bags_unreadable': sum(not (c['bag'] == 'none' or c['bag'].startswith('ok')) for c in cycles),
            'stop_s_median': float(np.median(stops)) if stops else None,
            'stop_s_max': float(max(stops)) if stops else None,
            'by_method': {m: sum(c['method'] == m for c in cycles) for m in METHODS},
            'by_moment': {m: sum(c['moment'] == m for c in cycles) for m in MOMENTS},
            'failed': [{k: c[k] for k in ('method', 'moment', 'seed', 'orphans', 'bag', 'launcher_hung', 'log_tail')}
                       for c in cycles if not c['ok']]}


def run_bench(quick: bool = False, scenarios: int = 50, journal: Optional[str] = None) -> list:
    """`scenarios` cycles one after another (each demo has the machine to itself); one summary row."""
    if quick:
        plan = [(method, moment, seed) for seed, (method, moment) in enumerate(QUICK_CYCLES)]
    else:
        plan = cycle_plan(scenarios, seed=0)
    return [summarise(run_jobs(plan, run_cycle, 'bench stops', processes=1, journal=journal))]
