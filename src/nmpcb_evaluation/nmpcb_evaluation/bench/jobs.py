"""Benchmark jobs in parallel over the cores, one thread each, with progress, resumable.

`run_jobs(jobs, worker, label, journal=path)`: each job is a tuple of plain values and its
result a JSON-able dict. With a journal, every finished job's result is appended to that JSONL
file at once, and a later call with the same journal skips the jobs it already holds: an
interrupted benchmark (Ctrl-C, a lost session) resumes where it stopped.
"""
from __future__ import annotations

import json
import multiprocessing
import os
import sys
import time
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence

from nmpcb_common.progress import progress


def one_thread() -> None:
    """Worker initialiser: one thread for the numerical libraries, as the timings assume."""
    os.environ['OMP_NUM_THREADS'] = '1'
    if 'torch' in sys.modules:
        sys.modules['torch'].set_num_threads(1)


def _key(job: tuple) -> str:
    return json.dumps(list(job))


def _journalled(journal: Optional[Path]) -> Dict[str, dict]:
    done: Dict[str, dict] = {}
    if journal is None or not journal.exists():
        return done
    for line in journal.read_text().splitlines():
        try:
            entry = json.loads(line)
            done[entry['job']] = entry['result']
        except (ValueError, KeyError, TypeError):
            continue      # a line cut short by the interruption: that job runs again
    return done


def run_jobs(jobs: Sequence[tuple], worker: Callable[[tuple], dict], label: str,
             processes: Optional[int] = None, journal: Optional[Path] = None) -> List[dict]:
    """Return the results of `worker(job)` for every job (in completion order).

    The jobs run in `processes` workers (default: one per core), skipping and reusing the jobs
    `journal` already holds.
    """
    journal = Path(journal) if journal else None
    done = _journalled(journal)
    results = [done[_key(j)] for j in jobs if _key(j) in done]
    todo = [j for j in jobs if _key(j) not in done]
    if results:
        print(f'{label}: {len(results)} of {len(jobs)} runs taken from {journal}', file=sys.stderr)
    if not todo:
        return results
    workers = max(1, min(processes or os.cpu_count() or 1, len(todo)))
    start = time.monotonic()
    pool = None
    if workers == 1:
        # In this process: a fork of a process that has used ROS (a test session) can inherit
        # a lock another thread held, and hang in rclpy.init.
        one_thread()
        finished = map(_keyed(worker), todo)
    else:
        pool = multiprocessing.get_context('fork').Pool(workers, initializer=one_thread)
        finished = pool.imap_unordered(_keyed(worker), todo)
    out = open(journal, 'a') if journal else None
    try:
        for i, (job, result) in enumerate(finished, 1):
            results.append(result)
            if out:
                out.write(json.dumps({'job': _key(job), 'result': result}) + '\n')
                out.flush()
            progress(i, len(todo), start, f'{label}: {len(jobs) - len(todo) + i}/{len(jobs)} runs')
    finally:
        if pool is not None:
            pool.terminate()
        if out:
            out.close()
    print(file=sys.stderr)
    return results


class _keyed:
    """worker(job) -> (job, result), picklable for the pool."""

    def __init__(self, worker: Callable[[tuple], dict]):
        self.worker = worker

    def __call__(self, job: tuple):
        return job, self.worker(job)
