"""Expert data for the Neural Dubins model: seeded scenario instances with expert trajectories.

They are written in shards (the format: nmpcb_planner.dataset) that a rerun skips, generated in
parallel by the benchmarks' job runner (bench/jobs.py): on this machine's cores, or on a Dask
cluster's workers, which send each shard back to be written here.

Pure numpy (no torch). A shard is `<out>/<split>/shard_<k>.npz` holding, for every kept
instance, the scenario as JSON (start, goal, obstacles, bounds) and its expert trajectory
[x, y, theta] of the rear-axle centre every control period. Instance seeds are
`split offset + k * shard_size + i`, so every shard is reproducible on its own; a seed makes a
`line` instance when `seed % line_every == line_every - 1`, else a `square` one.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

import numpy as np

from nmpcb_common.scenario import Scenario
from nmpcb_common.vehicle import VehicleParams
from nmpcb_evaluation.bench.jobs import run_jobs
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


def make_shard(split: str, index: int, count: int, params: DatasetParams) -> dict:
    """Generate one shard: its arrays (`scenarios`, `lengths`, `trajectories`), `kept`, `attempted`, `dropped`."""
    first = SPLIT_SEED_OFFSETS[split] + index * params.shard_size
    scenarios, trajectories, dropped = [], [], {}
    for seed in range(first, first + count):
        scenario = instance_scenario(seed, params)
        result = expert_trajectory(scenario, params.vehicle, params.expert)
        if result.trajectory is None:
            dropped[result.outcome] = dropped.get(result.outcome, 0) + 1
            continue
        scenarios.append(json.dumps(scenario.to_dict()))
        trajectories.append(result.trajectory)
    return {'scenarios': np.array(scenarios, dtype=str),
            'lengths': np.array([len(t) for t in trajectories], dtype=np.int64),
            'trajectories': np.concatenate(trajectories) if trajectories else np.zeros((0, 3)),
            'kept': len(scenarios), 'attempted': count, 'dropped': dropped}


def write_shard(out: Path, split: str, index: int, shard: dict) -> None:
    """Write a shard's arrays (atomically: a shard on disk is whole)."""
    path = shard_path(out, split, index)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix('.tmp.npz')
    np.savez(tmp, scenarios=shard['scenarios'], lengths=shard['lengths'], trajectories=shard['trajectories'])
    os.replace(tmp, path)


def _shard_job(job: tuple) -> dict:
    return make_shard(*job)


class _Writer:
    """Write each shard where `generate` runs as it arrives; keep only its counts."""

    def __init__(self, out: Path):
        self.out = out

    def __call__(self, job: tuple, shard: dict) -> dict:
        split, index, _, _ = job
        write_shard(self.out, split, index, shard)
        return {k: shard[k] for k in ('kept', 'attempted', 'dropped')}


def shard_jobs(out: Path, params: DatasetParams) -> List[tuple]:
    """Return the shards not yet on disk, as (split, index, count, params).

    The splits are interleaved so that a run stopped early still has both.
    """
    jobs = []
    for split in ('train', 'test'):
        total = getattr(params, split)
        for index in range((total + params.shard_size - 1) // params.shard_size):
            count = min(params.shard_size, total - index * params.shard_size)
            if not shard_path(out, split, index).exists():
                jobs.append((index * params.shard_size / total, (split, index, count, params)))
    return [job for _, job in sorted(jobs, key=lambda item: item[0])]


def generate(out: Path, params: DatasetParams = DatasetParams(), cluster: Optional[str] = None) -> dict:
    """Make every missing shard, `workers` in parallel (or on the Dask cluster at `cluster`), with progress.

    Ctrl-C (KeyboardInterrupt) stops it with the finished shards kept: a rerun continues.
    """
    jobs = shard_jobs(out, params)
    shards = run_jobs(jobs, _shard_job, 'nmpcb dataset', processes=params.workers, cluster=cluster,
                      receive=_Writer(Path(out)))
    summary = {'shards': len(jobs), 'kept': 0, 'attempted': 0, 'dropped': {}}
    for shard in shards:
        summary['kept'] += shard['kept']
        summary['attempted'] += shard['attempted']
        for reason, n in shard['dropped'].items():
            summary['dropped'][reason] = summary['dropped'].get(reason, 0) + n
    return summary
