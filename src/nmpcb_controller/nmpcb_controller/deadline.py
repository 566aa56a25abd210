"""Run a step in a thread of its own and wait for it only until a deadline (no rclpy here).

fatrop has no wall-time limit: now and then a solve runs to its iteration limit, past 100 ms
on a busy machine, and a node that waits for it sends no command for two control periods,
which the driver's watchdog brakes. CasADi releases the GIL while it solves, so the node's
thread can give up waiting at the deadline and command something itself; the late step
finishes in its thread, and no new one starts before it has.
"""
from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from typing import Any, Callable, Optional, Tuple

# What a call to DeadlineRunner.run came to.
DONE, LATE, BUSY = 'done', 'late', 'busy'


class DeadlineRunner:
    """One step at a time in a worker thread; `run` returns its result, or says it is late or busy."""

    def __init__(self, name: str):
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=name)
        self._late: Optional[Future] = None

    def run(self, timeout: float, step: Callable[..., Any], *args, **kwargs) -> Tuple[str, Any]:
        """(DONE, step's result) within `timeout` s; else (LATE, None), or (BUSY, None) while a late step runs.

        A late step's result is dropped when it ends; its exception, if it raised one, is
        raised by the next call.
        """
        if self._late is not None and not self._late.done():
            return BUSY, None
        self.settle()
        future = self._pool.submit(step, *args, **kwargs)
        try:
            return DONE, future.result(timeout=timeout)
        except FutureTimeout:
            self._late = future
            return LATE, None

    def settle(self) -> None:
        """Wait for a late step to end (before what the step uses is changed); drop its result."""
        if self._late is not None:
            late, self._late = self._late, None
            late.result()

    def close(self) -> None:
        """Wait for a step in flight and end the thread."""
        self._pool.shutdown(wait=True, cancel_futures=True)
