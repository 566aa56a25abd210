"""Stopping `nmpcb demo` at random leaves no process behind and a bag that reads."""
import os
import signal
import subprocess
import time
import uuid

import pytest

from nmpcb_evaluation.bench import stops


def test_the_hunt_finds_a_tagged_process_that_init_adopted():
    tag = uuid.uuid4().hex
    env = {**os.environ, stops.TAG: tag}
    # The shell exits at once: its background sleep is an orphan, adopted by init.
    subprocess.run(['sh', '-c', 'sleep 30 >/dev/null 2>&1 &'], env=env, check=True)
    deadline = time.monotonic() + 5
    while not (found := stops.processes_tagged(tag)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert len(found) == 1 and 'sleep 30' in next(iter(found.values()))
    for pid in found:
        os.kill(pid, signal.SIGKILL)
    assert stops.processes_tagged(uuid.uuid4().hex) == {}


def test_the_plan_covers_every_method_at_every_moment():
    plan = stops.cycle_plan(12, seed=5)
    assert {(method, moment) for method, moment, _ in plan} == {(a, b) for a in stops.METHODS for b in stops.MOMENTS}
    assert [seed for _, _, seed in plan] == list(range(5, 17))


@pytest.mark.slow
def test_stopping_the_demo_each_way_leaves_no_orphan_and_a_readable_bag():
    [row] = stops.run_bench(quick=True)
    assert row['cycles'] == len(stops.QUICK_CYCLES)
    assert row['ok'] == row['cycles'], [(f['method'], f['moment'], f['bag'], f['orphans'], f['log_tail'][-600:])
                                        for f in row['failed']]
    assert row['orphans'] == 0 and row['launchers_hung'] == 0 and row['bags_unreadable'] == 0
    assert row['bags_read'] >= 2          # the cycles stopped mid-drive and at the goal recorded
