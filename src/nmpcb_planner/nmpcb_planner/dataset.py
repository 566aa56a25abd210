"""The planner's training data on disk: shards of scenario instances with expert trajectories.

A shard is `<out>/<split>/shard_<k>.npz` holding, for every kept instance, the scenario as JSON
(start, goal, obstacles, bounds) and its expert trajectory [x, y, theta] of the rear-axle centre
every control period. nmpcb_evaluation.expert_data writes them; training reads them here.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Iterator, Tuple

import numpy as np

from nmpcb_common.scenario import Scenario, scenario_from_dict

SPLIT_SEED_OFFSETS = {'train': 0, 'test': 10_000_000}
# Scenario seeds the benchmarks evaluate on: far from both splits, so no run replays a training instance.
EVALUATION_SEED_BASE = 50_000_000


def shard_path(out: Path, split: str, index: int) -> Path:
    return Path(out) / split / f'shard_{index:05d}.npz'


def load_split(out: Path, split: str) -> Iterator[Tuple[Scenario, np.ndarray]]:
    """(scenario, trajectory (T, 3)) of every kept instance of a split, shard by shard."""
    for path in sorted((Path(out) / split).glob('shard_*[0-9].npz')):
        with np.load(path) as shard:
            offsets = np.concatenate([[0], np.cumsum(shard['lengths'])])
            trajectories = shard['trajectories']
            for i, text in enumerate(shard['scenarios']):
                yield (scenario_from_dict(json.loads(str(text)), f'{path.name}[{i}]'),
                       trajectories[offsets[i]:offsets[i + 1]])
