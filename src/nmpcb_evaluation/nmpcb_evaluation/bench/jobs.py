"""Benchmark jobs in parallel, one thread each, with progress, resumable: here or on a Dask cluster.

`run_jobs(jobs, worker, label, journal=path)`: each job is a tuple of plain values and its
result a JSON-able dict. With a journal, every finished job's result is appended to that JSONL
file at once, and a later call with the same journal skips the jobs it already holds: an
interrupted benchmark (Ctrl-C, a lost session) resumes where it stopped.

The jobs run in a pool of local processes, or, given `cluster` (a Dask scheduler's address,
`tcp://host:8786`), on that cluster's workers; either way the results come back to this process,
which journals them as they arrive. Dask is imported only then: the local path and the robot
never load it (docs/benchmarks.md, the engine: why Dask and not Ray).
"""
from __future__ import annotations

import json
import multiprocessing
import os
import signal
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, List, Optional, Sequence, Tuple

from nmpcb_common.progress import progress


def one_thread() -> None:
    """One thread for the numerical libraries, as the timings assume."""
    os.environ['OMP_NUM_THREADS'] = '1'
    if 'torch' in sys.modules:
        sys.modules['torch'].set_num_threads(1)


def _key(job: tuple) -> str:
    return json.dumps(list(job))


def _journalled(journal: Optional[Path]) -> dict:
    done: dict = {}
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
             processes: Optional[int] = None, journal: Optional[Path] = None, cluster: Optional[str] = None,
             receive: Optional[Callable[[tuple, dict], dict]] = None) -> List[dict]:
    """Return the results of `worker(job)` for every job, in the jobs' order.

    The jobs run in `processes` local workers (default: one per core), or on the Dask cluster at
    `cluster`, skipping and reusing the jobs `journal` already holds. `receive(job, result)`,
    where given, runs here on each result as it arrives and returns what to keep of it (before
    the journal), so that what a job made lands where this process runs.
    """
    journal = Path(journal) if journal else None
    done = _journalled(journal)
    results: List[Optional[dict]] = [done.get(_key(job)) for job in jobs] if done else [None] * len(jobs)
    todo = [(i, job) for i, job in enumerate(jobs) if results[i] is None]
    if len(todo) < len(jobs):
        print(f'{label}: {len(jobs) - len(todo)} of {len(jobs)} runs taken from {journal}', file=sys.stderr)
    if not todo:
        return results
    start = time.monotonic()
    out = open(journal, 'a') if journal else None
    try:
        with _finishing(todo, _Indexed(worker), processes, cluster) as finished:
            for n, (i, result) in enumerate(finished, 1):
                results[i] = receive(jobs[i], result) if receive else result
                if out:
                    out.write(json.dumps({'job': _key(jobs[i]), 'result': results[i]}) + '\n')
                    out.flush()
                progress(n, len(todo), start, f'{label}: {len(jobs) - len(todo) + n}/{len(jobs)} runs')
    finally:
        if out:
            out.close()
    print(file=sys.stderr)
    return results


@contextmanager
def _finishing(todo: List[Tuple[int, tuple]], worker: '_Indexed', processes: Optional[int],
               cluster: Optional[str]) -> Iterator[Iterator[Tuple[int, dict]]]:
    """Yield the (index, result) of each job as it finishes; what still runs is ended on the way out."""
    if cluster:
        from distributed import Client, as_completed
        with Client(cluster) as client:
            # pure=False: a job run again (a resumed sweep) runs, whatever the cluster remembers.
            futures = client.map(worker, todo, pure=False)
            try:
                # A job's exception comes back with its traceback; a worker that died on it
                # (Dask gives it to other workers first) as distributed.KilledWorker.
                yield (future.result() for future in as_completed(futures))
            finally:
                client.cancel(futures)
        return
    processes = max(1, min(processes or os.cpu_count() or 1, len(todo)))
    if processes == 1:
        # In this process: a fork of a process that has used ROS (a test session) can inherit
        # a lock another thread held, and hang in rclpy.init.
        yield map(worker, todo)
        return
    pool = multiprocessing.get_context('fork').Pool(processes, initializer=_parent_decides_the_stop)
    try:
        yield pool.imap_unordered(worker, todo)
    finally:
        pool.terminate()


def _parent_decides_the_stop() -> None:
    """In a pool worker: leave Ctrl-C and hang-ups to the parent, and let its terminate() end us.

    A worker forked inside `interrupted_by_signals` inherits its Python handlers, which run only
    when the worker's interpreter gets to them: one waiting for its next job never did, and the
    parent's terminate() joined it for ever.
    """
    for sig in (signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


class _Indexed:
    """(index, job) -> (index, worker(job)) with one numerical thread, picklable for the pool and Dask."""

    def __init__(self, worker: Callable[[tuple], dict]):
        self.worker = worker

    def __call__(self, indexed: Tuple[int, tuple]) -> Tuple[int, dict]:
        one_thread()
        index, job = indexed
        return index, self.worker(job)
