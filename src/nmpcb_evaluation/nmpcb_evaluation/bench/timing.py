"""Timing statistics shared by every benchmark, in the units docs/design.md names."""
from __future__ import annotations

import time
from typing import Callable, Dict, Sequence

import numpy as np


def stats_ms(seconds: Sequence[float]) -> Dict[str, float]:
    return millisecond_stats(np.asarray(seconds, dtype=float) * 1e3)


def millisecond_stats(ms: Sequence[float]) -> Dict[str, float]:
    ms = np.asarray(ms, dtype=float)
    if ms.size == 0:
        return {'median_ms': float('nan'), 'p95_ms': float('nan'), 'max_ms': float('nan'), 'samples': 0}
    return {'median_ms': float(np.median(ms)), 'p95_ms': float(np.percentile(ms, 95)),
            'max_ms': float(ms.max()), 'samples': int(ms.size)}


def time_calls(fn: Callable[[], object], repeats: int) -> list:
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return samples
