"""`nmpcb bench planner`: the Neural Dubins planner's time per step.

Its closed loop (with MDD-I, beside the obstacle-unaware Dubins reference) is a row pair of
`nmpcb bench tables`.

Step time: rasterise + network + Dubins, one torch thread, over poses along a seeded square's
start-goal line, the obstacles new objects every step (as from perception). Two rows: the map
unchanged (the planner reuses the CNN's feature Z, as with static obstacles) and a new map
every step (the CNN runs every step: the worst case). Closed loop:
`closed_loop.run_closed_loop` with the scenario's true obstacles, the paper-scale car, MDD-I at
its defaults.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from nmpcb_common.geometry import ConvexPolygon
from nmpcb_common.vehicle import VehicleParams
from nmpcb_evaluation.bench.timing import stats_ms
from nmpcb_planner.dataset import EVALUATION_SEED_BASE
from nmpcb_planner.planner import NeuralDubinsPlanner, PlannerParams
from nmpcb_sim.generators import generate_square


def _fresh(obstacles):
    """Return copies of the obstacles, as a new perception message would bring them."""
    return [ConvexPolygon(o.as_polygon(16).vertices) for o in obstacles]


def step_times(repeats: int, vehicle: VehicleParams, new_map: bool, torchscript: bool) -> list:
    samples = []
    scenario = generate_square(EVALUATION_SEED_BASE)
    planner = NeuralDubinsPlanner(PlannerParams(torchscript=torchscript), vehicle)
    start, goal = np.asarray(scenario.start), np.asarray(scenario.goal)
    for k in range(repeats):
        # Poses along the start-goal line, heading towards the goal.
        fraction = 0.8 * k / max(repeats - 1, 1)
        xy = start[:2] + fraction * (goal[:2] - start[:2])
        state = np.array([xy[0], xy[1], 3.0, np.arctan2(*(goal[:2] - start[:2])[::-1])])
        obstacles = _fresh(scenario.obstacles)
        if new_map:
            planner.forget_map()
        began = time.perf_counter()
        planner.plan(state, goal, obstacles, 0.1 * k)
        samples.append(time.perf_counter() - began)
    return samples


def run_bench(quick: bool = False) -> list:
    import torch
    torch.set_num_threads(1)
    vehicle = VehicleParams()
    repeats = 200 if quick else 2000
    # Eager and TorchScript interleaved per row pair, so that both see the same machine load.
    return [{'bench': 'planner', 'planner': 'neural_dubins', 'what': what, 'torchscript': torchscript,
             'threads': 1, **stats_ms(step_times(repeats, vehicle, new_map, torchscript)), 'runs': repeats}
            for what, new_map in (('step', False), ('step_new_map', True)) for torchscript in (False, True)]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true')
    parser.add_argument('--json', help='write the rows to this file')
    args = parser.parse_args(argv)
    rows = run_bench(args.quick)
    for row in rows:
        print(json.dumps(row), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
