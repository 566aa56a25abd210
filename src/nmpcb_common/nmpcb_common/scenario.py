"""A scenario: start, goal, obstacles and limits, and its hand-writable YAML format.

The YAML format (all lengths in metres, angles in radians, frame `odom`)::

    name: my_course
    bounds: [x_min, y_min, x_max, y_max]   # leaving them ends the run
    start: [x, y, theta]                    # rear-axle centre
    goal: [x, y, theta]
    goal_tolerance: 1.0                     # position tolerance
    time_limit: 120.0                       # seconds of simulated time
    obstacles:
      - {type: polygon, vertices: [[x, y], [x, y], [x, y]]}   # convex
      - {type: circle, center: [x, y], radius: r}
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import List

import numpy as np
import yaml

from nmpcb_common.geometry import Circle, ConvexPolygon, Obstacle


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file, the field and the problem."""


@dataclass
class Scenario:
    name: str
    start: np.ndarray
    goal: np.ndarray
    obstacles: List[Obstacle] = field(default_factory=list)
    bounds: np.ndarray = field(default_factory=lambda: np.array([-1e3, -1e3, 1e3, 1e3]))
    goal_tolerance: float = 1.0
    time_limit: float = 120.0

    def to_dict(self) -> dict:
        def obstacle(o):
            if isinstance(o, Circle):
                return {'type': 'circle', 'center': o.center.tolist(), 'radius': o.radius}
            return {'type': 'polygon', 'vertices': o.vertices.tolist()}
        return {'name': self.name, 'bounds': np.asarray(self.bounds).tolist(),
                'start': np.asarray(self.start).tolist(), 'goal': np.asarray(self.goal).tolist(),
                'goal_tolerance': self.goal_tolerance, 'time_limit': self.time_limit,
                'obstacles': [obstacle(o) for o in self.obstacles]}

    def dump(self, path: Path) -> None:
        Path(path).write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))


def _numbers(source: str, name: str, value, count: int) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ScenarioError(f'{source}: field {name!r}: expected {count} numbers, got {value!r}')
    if arr.size != count or not np.all(np.isfinite(arr)):
        raise ScenarioError(f'{source}: field {name!r}: expected {count} finite numbers, got {value!r}')
    return arr


def _positive(source: str, name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
        raise ScenarioError(f'{source}: field {name!r}: expected a positive number, got {value!r}')
    return float(value)


def scenario_from_dict(data, source: str = '<scenario>') -> Scenario:
    if not isinstance(data, dict):
        raise ScenarioError(f'{source}: expected a mapping at the top level, got {type(data).__name__}')
    known = {'name', 'bounds', 'start', 'goal', 'goal_tolerance', 'time_limit', 'obstacles'}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ScenarioError(f'{source}: unknown field(s) {unknown}; known: {sorted(known)}')
    for required in ('start', 'goal'):
        if required not in data:
            raise ScenarioError(f'{source}: field {required!r}: missing')
    obstacles: List[Obstacle] = []
    raw_obstacles = data.get('obstacles') or []
    if not isinstance(raw_obstacles, list):
        raise ScenarioError(f'{source}: field \'obstacles\': expected a list')
    for i, item in enumerate(raw_obstacles):
        where = f'obstacles[{i}]'
        if not isinstance(item, dict) or item.get('type') not in ('polygon', 'circle'):
            raise ScenarioError(f'{source}: field {where!r}: expected a mapping with type polygon or circle')
        try:
            if item['type'] == 'circle':
                obstacles.append(Circle(_numbers(source, where + '.center', item.get('center'), 2),
                                        _positive(source, where + '.radius', item.get('radius'))))
            else:
                vertices = item.get('vertices')
                if not isinstance(vertices, list) or len(vertices) < 3:
                    raise ScenarioError(f'{source}: field {where + ".vertices"!r}: expected at least 3 [x, y] pairs')
                pts = np.array([_numbers(source, f'{where}.vertices[{j}]', v, 2) for j, v in enumerate(vertices)])
                obstacles.append(ConvexPolygon(pts))
        except ScenarioError:
            raise
        except ValueError as err:
            raise ScenarioError(f'{source}: field {where!r}: {err}')
    scenario = Scenario(
        name=str(data.get('name', Path(source).stem)),
        start=_numbers(source, 'start', data['start'], 3),
        goal=_numbers(source, 'goal', data['goal'], 3),
        obstacles=obstacles,
        bounds=_numbers(source, 'bounds', data.get('bounds', [-1e3, -1e3, 1e3, 1e3]), 4),
        goal_tolerance=_positive(source, 'goal_tolerance', data.get('goal_tolerance', 1.0)),
        time_limit=_positive(source, 'time_limit', data.get('time_limit', 120.0)))
    x0, y0, x1, y1 = scenario.bounds
    if not (x0 < x1 and y0 < y1):
        raise ScenarioError(f'{source}: field \'bounds\': expected [x_min, y_min, x_max, y_max] with min < max')
    for name in ('start', 'goal'):
        x, y = getattr(scenario, name)[:2]
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            raise ScenarioError(f'{source}: field {name!r}: lies outside the bounds')
    return scenario


def read_scenario(path: Path) -> Scenario:
    """Read a scenario from a YAML file in the format above."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ScenarioError(f'{path}: cannot read: {err.strerror}')
    return parse_scenario(text, str(path))


def parse_scenario(text: str, source: str) -> Scenario:
    """Parse a scenario from YAML text; `source` names it in error messages."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ScenarioError(f'{source}: not valid YAML: {err}')
    return scenario_from_dict(data, source)
