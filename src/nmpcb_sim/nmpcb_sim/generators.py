"""The simulator's worlds: embedded scenarios by name, scenario files, and seeded generators.

The generators are of the paper's square and of our line (the format: nmpcb_common.scenario).
"""
from __future__ import annotations

import importlib.resources
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nmpcb_common.geometry import Circle, ConvexPolygon, Obstacle, wrap_angle
from nmpcb_common.scenario import Scenario, ScenarioError, parse_scenario, read_scenario


def load_scenario(path_or_name: str) -> Scenario:
    """Load a scenario file, or an embedded scenario by name (e.g. 'default')."""
    path = Path(path_or_name)
    if not path.suffix:
        embedded = importlib.resources.files('nmpcb_sim') / 'scenarios' / f'{path_or_name}.yaml'
        if not embedded.is_file():
            raise ScenarioError(f'{path_or_name}: no such scenario file or embedded scenario')
        return parse_scenario(embedded.read_text(), f'embedded:{path_or_name}')
    return read_scenario(path)


@dataclass(frozen=True)
class GeneratorParams:
    """Sizes for the paper-scale world; `scale` shrinks every length for a small car."""

    scale: float = 1.0
    min_obstacles: int = 4
    max_obstacles: int = 6
    min_radius: float = 1.5
    max_radius: float = 3.0
    min_gap: float = 4.0
    endpoint_clearance: float = 5.0
    polygon_fraction: float = 0.5
    line_min_radius: float = 1.0
    line_max_radius: float = 1.8
    line_min_gap: float = 1.0
    line_lateral_offset: float = 1.5


def _random_obstacle(rng: np.random.Generator, centre: np.ndarray, radius: float,
                     polygon_fraction: float) -> Obstacle:
    if rng.random() >= polygon_fraction:
        return Circle(centre, radius)
    sides = int(rng.integers(3, 7))
    angles = np.linspace(0, 2 * np.pi, sides, endpoint=False) + rng.uniform(-0.3, 0.3, sides)
    angles += rng.uniform(0, 2 * np.pi)
    return ConvexPolygon.from_points(centre + radius * np.column_stack([np.cos(angles), np.sin(angles)]))


def _place(rng, sample_centre, count, radii, min_gap, endpoint_clearance, start, goal, placed) -> None:
    """Rejection-sample `count` obstacles clear of the endpoints and `min_gap` apart."""
    for _ in range(200 * count):
        if count == 0:
            return
        centre = sample_centre()
        radius = rng.uniform(*radii)
        if min(np.hypot(*(centre - start[:2])), np.hypot(*(centre - goal[:2]))) < radius + endpoint_clearance:
            continue
        if any(np.hypot(*(centre - c)) < radius + r + min_gap for c, r in placed):
            continue
        placed.append((centre, radius))
        count -= 1


def generate_square(seed: int, params: GeneratorParams = GeneratorParams()) -> Scenario:
    """Generate the paper's square: 50 m x 50 m, start and goal boxes at opposite corners.

    It has 4-6 obstacles of which part are uniform over the square and the rest in a narrow
    diagonal corridor.
    """
    rng = np.random.default_rng(seed)
    s = params.scale
    size = 50.0 * s
    start = np.array([*rng.uniform(2 * s, 8 * s, 2), 0.0])
    goal = np.array([*rng.uniform(42 * s, 48 * s, 2), 0.0])
    heading = np.arctan2(goal[1] - start[1], goal[0] - start[0])
    start[2] = wrap_angle(heading + rng.uniform(-0.3, 0.3))
    goal[2] = wrap_angle(heading + rng.uniform(-0.3, 0.3))
    total = int(rng.integers(params.min_obstacles, params.max_obstacles + 1))
    corridor = int(rng.integers(1, total))
    direction = (goal[:2] - start[:2]) / np.hypot(*(goal[:2] - start[:2]))
    normal = np.array([-direction[1], direction[0]])
    placed: list = []

    def in_corridor():
        t = rng.uniform(0.2, 0.8)
        return start[:2] + t * (goal[:2] - start[:2]) + normal * rng.uniform(-3 * s, 3 * s)

    spacing = dict(radii=(params.min_radius * s, params.max_radius * s), min_gap=params.min_gap * s,
                   endpoint_clearance=params.endpoint_clearance * s, start=start, goal=goal, placed=placed)
    _place(rng, in_corridor, corridor, **spacing)
    _place(rng, lambda: rng.uniform(5 * s, size - 5 * s, 2), total - corridor, **spacing)
    obstacles = [_random_obstacle(rng, c, r, params.polygon_fraction) for c, r in placed]
    return Scenario(name=f'square_{seed}', start=start, goal=goal, obstacles=obstacles,
                    bounds=np.array([-5 * s, -5 * s, size + 5 * s, size + 5 * s]),
                    goal_tolerance=1.0 * s, time_limit=60.0)


def generate_line(seed: int, params: GeneratorParams = GeneratorParams()) -> Scenario:
    """Ours (the paper does not define it): start and goal at the ends of a straight 40 m line.

    It has 4-6 obstacles along it with lateral jitter so that the car must weave.
    """
    rng = np.random.default_rng(seed)
    s = params.scale
    length = 40.0 * s
    start = np.array([0.0, 0.0, 0.0])
    goal = np.array([length, 0.0, 0.0])
    total = int(rng.integers(params.min_obstacles, params.max_obstacles + 1))
    stations = np.linspace(0.15, 0.85, total) * length
    side = rng.choice([-1.0, 1.0])
    placed: list = []
    spacing = dict(radii=(params.line_min_radius * s, params.line_max_radius * s),
                   min_gap=params.line_min_gap * s, endpoint_clearance=params.endpoint_clearance * s,
                   start=start, goal=goal, placed=placed)
    for i, x in enumerate(stations):
        lateral = side * (-1) ** i * params.line_lateral_offset * s
        _place(rng, lambda x=x, lateral=lateral: np.array([x + rng.uniform(-1, 1) * s,
                                                           lateral + rng.uniform(-0.75, 0.75) * s]),
               1, **spacing)
    obstacles = [_random_obstacle(rng, c, r, params.polygon_fraction) for c, r in placed]
    return Scenario(name=f'line_{seed}', start=start, goal=goal, obstacles=obstacles,
                    bounds=np.array([-10 * s, -15 * s, length + 10 * s, 15 * s]),
                    goal_tolerance=1.0 * s, time_limit=60.0)


GENERATORS = {'square': generate_square, 'line': generate_line}


def make_scenario(spec: str, seed: int = 0, params: GeneratorParams = GeneratorParams()) -> Scenario:
    """'square' / 'line' (generated with the seed), an embedded name, or a YAML file path."""
    if spec in GENERATORS:
        return GENERATORS[spec](seed, params)
    return load_scenario(spec)

