"""Expert data for the Neural Dubins model: seeded scenario instances with expert trajectories.

They are written in shards (the format: nmpcb_planner.dataset) that a rerun skips, generated in
parallel.

Pure numpy (no torch). A shard is `<out>/<split>/shard_<k>.npz` holding, for every kept
instance, the scenario as JSON (start, goal, obstacles, bounds) and its expert trajectory
[x, y, theta] of the rear-axle centre every control period. Instance seeds are
`split offset + k * shard_size + i`, so every shard is reproducible on its own; a seed makes a
`line` instance when `seed % line_every == line_every - 1`, else a `square` one.
"""
from __future__ import annotations

import json
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import List, Tuple

import numpy as np

from nmpcb_common.progress import progress
from nmpcb_common.scenario import Scenario
from nmpcb_common.vehicle import VehicleParams
from nmpcb_evaluation.expert import ExpertParams, expert_trajectory
from nmpcb_planner.dataset import SPLIT_SEED_OFFSETS, shard_path
from nmpcb_sim.generators import GeneratorParams, generate_line, generate_square


@dataclass(frozen=True)
class DatasetParams:
    train: int = 12000                  # instances attempted for training (kept ones are fewer)
    test: int = 3000                    # instances attempted for the held-out test
    shard_size: int = 100
    line_every: int = 4                 # every 4th seed is a line instance, the rest squares
    polygon_fraction: float = 0.5       # share of polygon obstacles (the rest are circles)
    scale: float = 1.0                  # world size against the paper's (the generators' scale)
    workers: int = 2
    expert: ExpertParams = field(default_factory=ExpertParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)


def instance_scenario(seed: int, params: DatasetParams) -> Scenario:
    generator_params = GeneratorParams(scale=params.scale, polygon_fraction=params.polygon_fraction)
    if seed % params.line_every == params.line_every - 1:
        return generate_line(seed, generator_params)
    return generate_square(seed, generator_params)


def make_shard(out: Path, split: str, index: int, count: int, params: DatasetParams) -> Tuple[int, int, dict]:
    """Generate and write one shard (atomically); (kept, attempted, drop reasons)."""
    first = SPLIT_SEED_OFFSETS[split] + index * params.shard_size
    scenarios, trajectories, reasons = [], [], {}
    for seed in range(first, first + count):
        scenario = instance_scenario(seed, params)
        result = expert_trajectory(scenario, params.vehicle, params.expert)
        if result.trajectory is None:
            reasons[result.outcome] = reasons.get(result.outcome, 0) + 1
            continue
        scenarios.append(json.dumps(scenario.to_dict()))
        trajectories.append(result.trajectory)
    lengths = np.array([len(t) for t in trajectories], dtype=np.int64)
    path = shard_path(out, split, index)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix('.tmp.npz')
    np.savez(tmp, scenarios=np.array(scenarios, dtype=str), lengths=lengths,
             trajectories=np.concatenate(trajectories) if trajectories else np.zeros((0, 3)))
    os.replace(tmp, path)
    return len(scenarios), count, reasons


def _shard_job(job):
    return make_shard(*job)


def _ignore_interrupts() -> None:
    # Ctrl-C reaches the whole process group; the parent alone handles it and ends the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def shard_jobs(out: Path, params: DatasetParams) -> List[tuple]:
    """Return the shards not yet on disk, as (out, split, index, count, params).

    The splits are interleaved so that a run stopped early still has both.
    """
    jobs = []
    for split in ('train', 'test'):
        total = getattr(params, split)
        for index in range((total + params.shard_size - 1) // params.shard_size):
            count = min(params.shard_size, total - index * params.shard_size)
            if not shard_path(out, split, index).exists():
                jobs.append((index * params.shard_size / total, (Path(out), split, index, count, params)))
    return [job for _, job in sorted(jobs, key=lambda item: item[0])]


def generate(out: Path, params: DatasetParams = DatasetParams()) -> dict:
    """Make every missing shard, `workers` in parallel, with a progress line.

    Ctrl-C stops cleanly (finished shards stay, a rerun continues).
    """
    jobs = shard_jobs(out, params)
    summary = {'shards': len(jobs), 'kept': 0, 'attempted': 0, 'dropped': {}}
    if not jobs:
        return summary
    started = time.monotonic()
    progress(0, len(jobs), started)
    previous = signal.signal(signal.SIGTERM, _interrupt)
    with get_context('spawn').Pool(params.workers, initializer=_ignore_interrupts) as pool:
        try:
            for i, (kept, attempted, reasons) in enumerate(pool.imap_unordered(_shard_job, jobs), 1):
                summary['kept'] += kept
                summary['attempted'] += attempted
                for reason, n in reasons.items():
                    summary['dropped'][reason] = summary['dropped'].get(reason, 0) + n
                progress(i, len(jobs), started, f'kept {summary["kept"]}/{summary["attempted"]}')
        except KeyboardInterrupt:
            pool.terminate()
            sys.stderr.write('\ninterrupted: finished shards are kept; rerun to continue\n')
            raise
        finally:
            signal.signal(signal.SIGTERM, previous)
    sys.stderr.write('\n')
    return summary
