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
    moving_obstacles:                       # walkers (nmpcb_common.moving), shapes given where they start
      - {type: circle, center: [x, y], radius: r, velocity: [vx, vy], delay: 0.0}
      - {type: polygon, vertices: [[x, y], ...], path: [[x, y], ...], speed: 1.0, at_end: reverse}

A moving obstacle has the fields of its shape and either `velocity` (m/s, straight on for ever)
or a `path` its reference point walks at `speed` (m/s), then at its end does `at_end`: `stop`
(the default), `loop` or `reverse`; `delay` (s, default 0) holds it where it starts after the
run's start. Its clock is the run's: it stands until the first command tells the car to move.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import List

import numpy as np
import yaml

from nmpcb_common.geometry import Circle, ConvexPolygon, Obstacle
from nmpcb_common.moving import AT_END, MovingObstacle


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
    moving_obstacles: List[MovingObstacle] = field(default_factory=list)

    def to_dict(self) -> dict:
        data = {'name': self.name, 'bounds': np.asarray(self.bounds).tolist(),
                'start': np.asarray(self.start).tolist(), 'goal': np.asarray(self.goal).tolist(),
                'goal_tolerance': self.goal_tolerance, 'time_limit': self.time_limit,
                'obstacles': [_shape_dict(o) for o in self.obstacles]}
        if self.moving_obstacles:      # a static scenario's file stays as it always was
            data['moving_obstacles'] = [_moving_dict(m) for m in self.moving_obstacles]
        return data

    def dump(self, path: Path) -> None:
        Path(path).write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))


def _shape_dict(o: Obstacle) -> dict:
    if isinstance(o, Circle):
        return {'type': 'circle', 'center': o.center.tolist(), 'radius': o.radius}
    return {'type': 'polygon', 'vertices': o.vertices.tolist()}


def _moving_dict(m: MovingObstacle) -> dict:
    data = _shape_dict(m.shape)
    if m.velocity is not None:
        data['velocity'] = m.velocity.tolist()
    else:
        data.update(path=m.path.tolist(), speed=m.speed, at_end=m.at_end)
    data['delay'] = m.delay
    return data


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


def _non_negative(source: str, name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
        raise ScenarioError(f'{source}: field {name!r}: expected a number >= 0, got {value!r}')
    return float(value)


SHAPE_FIELDS = {'type', 'center', 'radius', 'vertices'}
MOTION_FIELDS = {'velocity', 'path', 'speed', 'at_end', 'delay'}


def _shape(source: str, where: str, item) -> Obstacle:
    """Read the shape of an obstacle entry (a mapping with type polygon or circle)."""
    if not isinstance(item, dict) or item.get('type') not in ('polygon', 'circle'):
        raise ScenarioError(f'{source}: field {where!r}: expected a mapping with type polygon or circle')
    try:
        if item['type'] == 'circle':
            return Circle(_numbers(source, where + '.center', item.get('center'), 2),
                          _positive(source, where + '.radius', item.get('radius')))
        vertices = item.get('vertices')
        if not isinstance(vertices, list) or len(vertices) < 3:
            raise ScenarioError(f'{source}: field {where + ".vertices"!r}: expected at least 3 [x, y] pairs')
        return ConvexPolygon(np.array([_numbers(source, f'{where}.vertices[{j}]', v, 2)
                                       for j, v in enumerate(vertices)]))
    except ScenarioError:
        raise
    except ValueError as err:
        raise ScenarioError(f'{source}: field {where!r}: {err}')


def _moving(source: str, where: str, item) -> MovingObstacle:
    """Read a moving obstacle entry: its shape, then `velocity` or `path` + `speed` (+ `at_end`), `delay`."""
    shape = _shape(source, where, item)
    unknown = sorted(set(item) - SHAPE_FIELDS - MOTION_FIELDS)
    if unknown:
        raise ScenarioError(f'{source}: field {where!r}: unknown field(s) {unknown}')
    if ('velocity' in item) == ('path' in item):
        raise ScenarioError(f'{source}: field {where!r}: expected either velocity or path')
    delay = _non_negative(source, where + '.delay', item.get('delay', 0.0))
    if 'velocity' in item:
        return MovingObstacle(shape, velocity=_numbers(source, where + '.velocity', item['velocity'], 2),
                              delay=delay)
    path = item['path']
    if not isinstance(path, list) or not path:
        raise ScenarioError(f'{source}: field {where + ".path"!r}: expected a list of [x, y] pairs')
    points = np.array([_numbers(source, f'{where}.path[{j}]', v, 2) for j, v in enumerate(path)])
    at_end = item.get('at_end', 'stop')
    if at_end not in AT_END:
        raise ScenarioError(f'{source}: field {where + ".at_end"!r}: expected one of {list(AT_END)}, got {at_end!r}')
    try:
        return MovingObstacle(shape, path=points, speed=_positive(source, where + '.speed', item.get('speed')),
                              at_end=at_end, delay=delay)
    except ValueError as err:
        raise ScenarioError(f'{source}: field {where!r}: {err}')


def _entries(source: str, data: dict, name: str) -> list:
    entries = data.get(name) or []
    if not isinstance(entries, list):
        raise ScenarioError(f'{source}: field {name!r}: expected a list')
    return entries


def scenario_from_dict(data, source: str = '<scenario>') -> Scenario:
    if not isinstance(data, dict):
        raise ScenarioError(f'{source}: expected a mapping at the top level, got {type(data).__name__}')
    known = {'name', 'bounds', 'start', 'goal', 'goal_tolerance', 'time_limit', 'obstacles', 'moving_obstacles'}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ScenarioError(f'{source}: unknown field(s) {unknown}; known: {sorted(known)}')
    for required in ('start', 'goal'):
        if required not in data:
            raise ScenarioError(f'{source}: field {required!r}: missing')
    obstacles = [_shape(source, f'obstacles[{i}]', item) for i, item in enumerate(_entries(source, data, 'obstacles'))]
    moving = [_moving(source, f'moving_obstacles[{i}]', item)
              for i, item in enumerate(_entries(source, data, 'moving_obstacles'))]
    scenario = Scenario(
        name=str(data.get('name', Path(source).stem)),
        start=_numbers(source, 'start', data['start'], 3),
        goal=_numbers(source, 'goal', data['goal'], 3),
        obstacles=obstacles,
        moving_obstacles=moving,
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
