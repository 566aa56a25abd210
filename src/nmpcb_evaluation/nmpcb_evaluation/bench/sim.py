"""`nmpcb bench sim`: LiDAR ray-cast time and simulation step time."""
from __future__ import annotations

import time

import numpy as np

from nmpcb_common.vehicle import VehicleParams
from nmpcb_evaluation.bench.timing import stats_ms, time_calls
from nmpcb_sim.generators import GeneratorParams, generate_square
from nmpcb_sim.lidar import Lidar, LidarParams
from nmpcb_sim.world import SimParams, Simulator

CONTROL_PERIOD_S = 0.1


def _ten_obstacles(seed: int):
    scenario = generate_square(seed, GeneratorParams(min_obstacles=10, max_obstacles=10, min_gap=1.0))
    return scenario, scenario.obstacles


def run_bench(quick: bool = False) -> list:
    repeats = 200 if quick else 2000
    rows = []
    scenario, obstacles = _ten_obstacles(0)
    pose = np.array([25.0, 25.0, 0.3])
    for beams in (360, 720):
        lidar = Lidar(LidarParams(beams=beams, range_max=30.0), np.random.default_rng(0))
        lidar.scan(pose, obstacles)
        samples = time_calls(lambda: lidar.scan(pose, obstacles), repeats)
        rows.append({'bench': 'sim', 'what': 'lidar_scan', 'beams': beams, 'obstacles': len(obstacles),
                     **stats_ms(samples), 'runs': repeats})
    samples = []
    while len(samples) < repeats:
        # A fresh car every 10 s of driving, so it stays inside the world and clear of obstacles.
        sim = Simulator(scenario, VehicleParams(), SimParams())
        for _ in range(100):
            start = time.perf_counter()
            sim.command(1.0, 0.0)
            sim.step(CONTROL_PERIOD_S)
            samples.append(time.perf_counter() - start)
    rows.append({'bench': 'sim', 'what': 'step_per_control_period', 'obstacles': len(obstacles),
                 'physics_rate_hz': SimParams().physics_rate, 'period_s': CONTROL_PERIOD_S,
                 **stats_ms(samples), 'runs': repeats})
    return rows
