"""How long perception takes per scan, on real recordings and on simulated scans.

`run_bench(quick)` returns one row per (source, beams):
{'bench': 'perception', 'source', 'beams', 'median_ms', 'p95_ms', 'max_ms', 'cpu_median_ms', 'cpu_p95_ms',
'polygons_mean', 'runs'}. Times are per `ScanToPolygons.process` call (odometry buffering excluded):
wall-clock, and the CPU time of the calling thread (what another process on the core does not inflate).

Sources: `fr079_sick` (SICK LMS, 360 beams, the recording's odometry), `ccny_hokuyo` (Hokuyo
URG, 681 beams, the real ~720-beam case; no odometry, so a fixed sensor without memory), each
where its recording is there (nmpcb_evaluation.recorded), and `sim_square` / `sim_line`
(nmpcb_sim's LiDAR ray-casting the obstacles of the paper's scenarios from poses along the
start-goal line, 360 and 720 beams).
"""
from __future__ import annotations

import time
from dataclasses import replace
from typing import List

import numpy as np

from nmpcb_evaluation.recorded import HOKUYO_BAG, SICK_BAG, Recording, load_recording, recording_path
from nmpcb_perception.params import PerceptionParams
from nmpcb_perception.pipeline import ScanToPolygons

SIM_NOISE_STD = 0.01      # m, as config/sim_paper.yaml's lidar
SIM_SPEED_STEP = 0.4      # m between scans: 4 m/s at 10 Hz
HOKUYO_PARAMS = replace(PerceptionParams(), fixed_sensor=True, persistence_time=0.0)


def _recorded(recording: Recording, limit: int):
    """(odometry, None) and (None, scan) items in stamp order."""
    odom = recording.odom
    fed = 0
    for scan in recording.scans[:limit]:
        while fed < len(odom) and odom[fed, 0] <= scan.stamp:
            yield odom[fed], None
            fed += 1
        yield None, scan


def _simulated(kind: str, beams: int, scans: int, seed: int = 0):
    """(odometry, None) and (None, scan) items of the car driving the scenario's start-goal line."""
    from nmpcb_sim.generators import generate_line, generate_square
    from nmpcb_sim.lidar import Lidar, LidarParams

    scenario = (generate_square if kind == 'square' else generate_line)(seed)
    lidar = Lidar(LidarParams(beams=beams, noise_std=SIM_NOISE_STD), rng=np.random.default_rng(seed))
    start, goal = scenario.start[:2], scenario.goal[:2]
    heading = float(np.arctan2(*(goal - start)[::-1]))
    length = float(np.hypot(*(goal - start)))
    for k in range(scans):
        along = (k * SIM_SPEED_STEP) % length
        pose = np.array([*(start + along / length * (goal - start)), heading])
        stamp = 0.1 * k
        scan = lidar.scan_data(pose, scenario.obstacles, stamp)
        yield (stamp, *pose), None
        yield None, scan


def run_bench(quick: bool = False) -> List[dict]:
    rows = []
    scans = 200 if quick else 2000
    sick_path, hokuyo_path = recording_path(SICK_BAG), recording_path(HOKUYO_BAG)
    if sick_path is not None:
        sick = load_recording(sick_path)
        rows.append({'bench': 'perception', 'source': 'fr079_sick', 'beams': len(sick.scans[0].ranges),
                     **_timed_feed(ScanToPolygons(PerceptionParams()), _recorded(sick, scans))})
    if hokuyo_path is not None:
        hokuyo = load_recording(hokuyo_path)
        feed = ((None, s) for s in hokuyo.scans[:scans])
        rows.append({'bench': 'perception', 'source': 'ccny_hokuyo', 'beams': len(hokuyo.scans[0].ranges),
                     **_timed_feed(ScanToPolygons(HOKUYO_PARAMS), feed)})
    sim_params = replace(PerceptionParams(), range_noise=6 * SIM_NOISE_STD)
    for kind in ('square', 'line'):
        for beams in (360, 720):
            feed = _simulated(kind, beams, 50 if quick else 300)
            rows.append({'bench': 'perception', 'source': f'sim_{kind}', 'beams': beams,
                         **_timed_feed(ScanToPolygons(sim_params), feed)})
    return rows


def _timed_feed(core: ScanToPolygons, feed) -> dict:
    """Feed (odometry, None) and (None, scan) items in order; time each scan."""
    times, cpu_times, polygons = [], [], []
    for odom, scan in feed:
        if scan is None:
            core.add_odometry(*odom)
            continue
        start, cpu_start = time.perf_counter(), time.thread_time()
        result = core.process(scan)
        cpu_times.append(time.thread_time() - cpu_start)
        times.append(time.perf_counter() - start)
        polygons.append(len(result.obstacles))
    ms, cpu_ms = np.array(times) * 1e3, np.array(cpu_times) * 1e3
    return {'median_ms': float(np.median(ms)), 'p95_ms': float(np.percentile(ms, 95)),
            'max_ms': float(ms.max()), 'cpu_median_ms': float(np.median(cpu_ms)),
            'cpu_p95_ms': float(np.percentile(cpu_ms, 95)), 'polygons_mean': float(np.mean(polygons)),
            'runs': len(ms)}


if __name__ == '__main__':
    for row in run_bench(quick=True):
        print(row)
