"""Perception's CPU per scan, the noise measured on every scan (noise_interval 1, as before ad52e51) or one in 10."""
from dataclasses import replace

import numpy as np

from nmpcb_evaluation.bench.perception import SIM_NOISE_STD, _simulated, _timed_feed
from nmpcb_perception.params import PerceptionParams
from nmpcb_perception.pipeline import ScanToPolygons

base = replace(PerceptionParams(), range_noise=6 * SIM_NOISE_STD)
rows = {1: [], 10: []}
for _ in range(3):
    for every in (1, 10):
        row = _timed_feed(ScanToPolygons(replace(base, noise_interval=every)), _simulated('line', 720, 300))
        rows[every].append(row['cpu_median_ms'])
for every, medians in rows.items():
    print(f'noise_interval {every}: CPU median per scan, 3 rounds of 300 scans: {np.round(medians, 3)}, '
          f'mean {np.mean(medians):.3f} ms')
print(f'saved {np.mean(rows[1]) - np.mean(rows[10]):.3f} ms a scan')
