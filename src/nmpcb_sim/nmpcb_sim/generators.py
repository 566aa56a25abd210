"""The simulator's worlds: embedded scenarios by name, scenario files, and seeded generators.

The generators are of the paper's square and of our line (the format: nmpcb_common.scenario),
the harder static families, and those with walkers (moving obstacles): crossing, square_dynamic.
"""
from __future__ import annotations

import importlib.resources
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Optional

import numpy as np

from nmpcb_common.geometry import Circle, ConvexPolygon, Obstacle, clearance, wrap_angle
from nmpcb_common.moving import MovingObstacle
from nmpcb_common.params import param
from nmpcb_common.scenario import Scenario, ScenarioError, parse_scenario, read_scenario
from nmpcb_common.search import SearchParams, grid_path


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
    """Sizes for the paper-scale world; `scale` shrinks every length for a small car.

    The car's width and the controller's margin (not scaled: they are the car's own) set what
    the gap family calls passable and what the solvability check asks of a way.
    """

    scale: float = param(1.0, '', "world size against the paper's: every length below is multiplied by it")
    min_obstacles: int = param(4, '', 'square, line: fewest obstacles')
    max_obstacles: int = param(6, '', 'square, line: most obstacles')
    min_radius: float = param(1.5, 'm', 'square and the large families: smallest obstacle radius')
    max_radius: float = param(3.0, 'm', 'square and the large families: largest obstacle radius')
    min_gap: float = param(4.0, 'm', 'square: least distance between two obstacles')
    endpoint_clearance: float = param(5.0, 'm', 'least distance of an obstacle from start and goal')
    polygon_fraction: float = param(0.5, '', 'share of polygon obstacles (the rest are circles)')
    line_min_radius: float = param(1.0, 'm', 'line: smallest obstacle radius')
    line_max_radius: float = param(1.8, 'm', 'line: largest obstacle radius')
    line_min_gap: float = param(1.0, 'm', 'line, line_large: least distance between two obstacles')
    line_lateral_offset: float = param(1.5, 'm', 'line: obstacles alternate this far to either side')
    large_lateral_offset: float = param(4.0, 'm', 'line_large: obstacles jitter up to this far to either side')
    dense_min_obstacles: int = param(8, '', 'dense: fewest obstacles')
    dense_max_obstacles: int = param(12, '', 'dense: most obstacles')
    dense_min_gap: float = param(2.5, 'm', 'dense: least distance between two obstacles')
    gap_extra_min: float = param(0.3, 'm', 'gap: a passable gap is wider than the car plus twice the margin by '
                                 'at least this; a blocked one narrower by at least this')
    gap_extra_max: float = param(1.0, 'm', 'gap: ... and by at most this')
    gap_blocked_fraction: float = param(1 / 3, '', 'gap: share of seeds whose gap the car cannot pass')
    footprint_width: float = param(1.6, 'm', "the car's width (not scaled)")
    margin: float = param(0.3, 'm', "the controller's clearance margin (not scaled)")
    search_resolution: float = param(0.5, 'm', 'cell size of the solvability search')
    car_speed: float = param(3.0, 'm/s', "crossing, square_dynamic: the car's nominal speed (the planner's "
                             'reference speed, not scaled): walkers are timed to meet a car driving it')
    crossing_min_walkers: int = param(1, '', 'crossing: fewest walkers')
    crossing_max_walkers: int = param(4, '', 'crossing: most walkers')
    dynamic_min_walkers: int = param(1, '', 'square_dynamic: fewest walkers')
    dynamic_max_walkers: int = param(3, '', 'square_dynamic: most walkers')
    walker_min_speed: float = param(0.5, 'm/s', 'walkers: slowest (scaled as the lengths are)')
    walker_max_speed: float = param(1.5, 'm/s', 'walkers: fastest (scaled as the lengths are)')
    walker_min_radius: float = param(0.3, 'm', 'walkers: smallest radius')
    walker_max_radius: float = param(0.6, 'm', 'walkers: largest radius')
    walker_polygon_fraction: float = param(0.25, '', 'walkers: share of polygons (carts; the rest are circles)')
    walker_min_offset: float = param(3.0, 'm', "walkers: least way walked from the start to the car's way, and "
                                     'beyond it to where a path ends')
    walker_max_offset: float = param(10.0, 'm', 'walkers: ... and the most')
    walker_max_skew: float = param(0.5, 'rad', "walkers: most angle between a walker's heading and square across "
                                   "the car's way")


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
    return _square(rng, f'square_{seed}', params, params.min_obstacles, params.max_obstacles, params.min_gap,
                   corridor_share=None)


def _square(rng, name: str, params: GeneratorParams, fewest: int, most: int, min_gap: float,
            corridor_share) -> Scenario:
    """Make the square world: start and goal at opposite corners, obstacles around the diagonal.

    `corridor_share` of the obstacles lie in the diagonal corridor (None: 1 to all but one, at
    random), the rest uniform over the square.
    """
    s = params.scale
    size = 50.0 * s
    start = np.array([*rng.uniform(2 * s, 8 * s, 2), 0.0])
    goal = np.array([*rng.uniform(42 * s, 48 * s, 2), 0.0])
    heading = np.arctan2(goal[1] - start[1], goal[0] - start[0])
    start[2] = wrap_angle(heading + rng.uniform(-0.3, 0.3))
    goal[2] = wrap_angle(heading + rng.uniform(-0.3, 0.3))
    total = int(rng.integers(fewest, most + 1))
    corridor = int(rng.integers(1, total)) if corridor_share is None else int(round(corridor_share * total))
    direction = (goal[:2] - start[:2]) / np.hypot(*(goal[:2] - start[:2]))
    normal = np.array([-direction[1], direction[0]])
    placed: list = []

    def in_corridor():
        t = rng.uniform(0.2, 0.8)
        return start[:2] + t * (goal[:2] - start[:2]) + normal * rng.uniform(-3 * s, 3 * s)

    spacing = dict(radii=(params.min_radius * s, params.max_radius * s), min_gap=min_gap * s,
                   endpoint_clearance=params.endpoint_clearance * s, start=start, goal=goal, placed=placed)
    _place(rng, in_corridor, corridor, **spacing)
    _place(rng, lambda: rng.uniform(5 * s, size - 5 * s, 2), total - corridor, **spacing)
    obstacles = [_random_obstacle(rng, c, r, params.polygon_fraction) for c, r in placed]
    return Scenario(name=name, start=start, goal=goal, obstacles=obstacles,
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


# --- the harder families -----------------------------------------------------------------
# Each is seeded and checked solvable by the A* search on the true map before it is returned:
# a path exists whose rear axle keeps half the car's width plus the margin from every obstacle.

SOLVE_ATTEMPTS = 50


def solvable(scenario: Scenario, params: GeneratorParams) -> bool:
    """Whether the A* search finds a way from start to goal for the car of `params`."""
    clear = params.footprint_width / 2 + params.margin
    search = SearchParams(resolution=params.search_resolution * params.scale, inflation=clear,
                          preferred_clearance=clear + params.scale)
    return grid_path(scenario.start, scenario.goal, scenario.obstacles, scenario.bounds, search) is not None


def _first_solvable(name: str, seed: int, params: GeneratorParams, attempt_fn) -> Scenario:
    """Return the first solvable scenario `attempt_fn(rng)` makes from the seed's random stream.

    An attempt that returns None (it could not place what the family asks for) is skipped.
    """
    for attempt in range(SOLVE_ATTEMPTS):
        scenario = attempt_fn(np.random.default_rng([seed, attempt]))
        if scenario is not None and solvable(scenario, params):
            return replace(scenario, name=f'{name}_{seed}')
    raise RuntimeError(f'{name}: no solvable scenario for seed {seed} in {SOLVE_ATTEMPTS} attempts')


# Room between the obstacles and the world's edge across the line, as the line family leaves it
# (its obstacles reach 2.25 m off the line, its edge 15 m) [m, at scale 1].
LINE_ROOM = 12.75


def _line_world(params: GeneratorParams, name: str, start, goal, obstacles) -> Scenario:
    """Make a 40 m line world; its edges leave the line family's room beside the obstacles."""
    s = params.scale
    length = 40.0 * s
    reach = max((abs(o.centroid[1]) + o.bounding_radius for o in obstacles), default=0.0)
    half = max(15.0 * s, reach + LINE_ROOM * s)
    return Scenario(name=name, start=np.asarray(start, dtype=float), goal=np.asarray(goal, dtype=float),
                    obstacles=obstacles, bounds=np.array([-10 * s, -half, length + 10 * s, half]),
                    goal_tolerance=1.0 * s, time_limit=60.0)


def generate_line_large(seed: int, params: GeneratorParams = GeneratorParams()) -> Scenario:
    """Generate the line with the square's obstacle sizes and lateral jitter up to +-4 m."""
    s = params.scale

    def attempt(rng):
        start, goal = np.array([0.0, 0.0, 0.0]), np.array([40.0 * s, 0.0, 0.0])
        total = int(rng.integers(params.min_obstacles, params.max_obstacles + 1))
        placed: list = []
        spacing = dict(radii=(params.min_radius * s, params.max_radius * s), min_gap=params.line_min_gap * s,
                       endpoint_clearance=params.endpoint_clearance * s, start=start, goal=goal, placed=placed)
        for x in np.linspace(0.15, 0.85, total) * 40.0 * s:
            _place(rng, lambda x=x: np.array([x + rng.uniform(-1, 1) * s,
                                              rng.uniform(-1, 1) * params.large_lateral_offset * s]), 1, **spacing)
        obstacles = [_random_obstacle(rng, c, r, params.polygon_fraction) for c, r in placed]
        return _line_world(params, 'line_large', start, goal, obstacles)
    return _first_solvable('line_large', seed, params, attempt)


def generate_dense(seed: int, params: GeneratorParams = GeneratorParams()) -> Scenario:
    """Generate the square with 8-12 obstacles, half of them in the diagonal corridor."""
    def attempt(rng):
        scenario = _square(rng, 'dense', params, params.dense_min_obstacles, params.dense_max_obstacles,
                           params.dense_min_gap, corridor_share=0.5)
        return scenario if len(scenario.obstacles) >= params.dense_min_obstacles else None
    return _first_solvable('dense', seed, params, attempt)


def generate_gap(seed: int, params: GeneratorParams = GeneratorParams()) -> Scenario:
    """Generate the line with two obstacles across the way and a gap between them.

    The gap is passable by gap_extra (0.3-1.0 m) beyond the car's width plus twice the margin,
    or, in a share `gap_blocked_fraction` of the seeds, narrower than that: then the car must go
    around. Each obstacle is a circle or a box whose face towards the gap is its edge.
    """
    s = params.scale
    clear = params.footprint_width + 2 * params.margin

    def attempt(rng):
        start, goal = np.array([0.0, 0.0, 0.0]), np.array([40.0 * s, 0.0, 0.0])
        blocked = rng.random() < params.gap_blocked_fraction
        extra = rng.uniform(-params.gap_extra_max, -params.gap_extra_min) if blocked else \
            rng.uniform(params.gap_extra_min, params.gap_extra_max)
        width = max(clear + extra * s, 0.2 * s)
        x = rng.uniform(0.4, 0.6) * 40.0 * s
        centre = rng.uniform(-1.5, 1.5) * s
        obstacles = []
        for side in (-1.0, 1.0):
            edge = centre + side * width / 2
            if rng.random() < 0.5:
                radius = rng.uniform(params.min_radius, params.max_radius) * s
                obstacles.append(Circle([x, edge + side * radius], radius))
            else:
                along, across = rng.uniform(1.5, 5.0) * s, rng.uniform(2.0, 5.0) * s
                obstacles.append(ConvexPolygon.rectangle(x, edge + side * across / 2, along, across))
        return _line_world(params, 'gap', start, goal, obstacles)
    return _first_solvable('gap', seed, params, attempt)


def generate_trap(seed: int, params: GeneratorParams = GeneratorParams()) -> Scenario:
    """Generate the line with a cul-de-sac facing the start on the way to the goal.

    Three walls (two sides and a back) make a U 4-7 m wide and 4-8 m deep, open towards the
    start; the straight way to the goal leads into it. The car must avoid it or back out.
    """
    s = params.scale

    def attempt(rng):
        start, goal = np.array([0.0, 0.0, 0.0]), np.array([40.0 * s, 0.0, 0.0])
        inner, depth = rng.uniform(4.0, 7.0) * s, rng.uniform(4.0, 8.0) * s
        thickness = rng.uniform(0.5, 1.0) * s
        mouth = rng.uniform(0.35, 0.5) * 40.0 * s
        centre = rng.uniform(-1.0, 1.0) * s
        yaw = rng.uniform(-0.3, 0.3)
        outer = inner + 2 * thickness
        pieces = [(depth / 2, centre + (inner + thickness) / 2, depth, thickness),     # left wall
                  (depth / 2, centre - (inner + thickness) / 2, depth, thickness),     # right wall
                  (depth + thickness / 2, centre, thickness, outer)]                   # back wall
        c, sn = np.cos(yaw), np.sin(yaw)
        obstacles = []
        for along, across, length, width in pieces:
            local = np.array([along, across - centre])
            x = mouth + c * local[0] - sn * local[1]
            y = centre + sn * local[0] + c * local[1]
            obstacles.append(ConvexPolygon.rectangle(x, y, length, width, yaw))
        return _line_world(params, 'trap', start, goal, obstacles)
    return _first_solvable('trap', seed, params, attempt)


def generate_reverse_start(seed: int, params: GeneratorParams = GeneratorParams()) -> Scenario:
    """Generate the square with the start heading pointing away from the goal (90-180 deg).

    The world is 10 m larger on every side than the square's, room to turn round.
    """
    s = params.scale

    def attempt(rng):
        base = _square(rng, 'reverse_start', params, params.min_obstacles, params.max_obstacles, params.min_gap,
                       corridor_share=None)
        start = base.start.copy()
        heading = np.arctan2(base.goal[1] - start[1], base.goal[0] - start[0])
        start[2] = wrap_angle(heading + rng.choice([-1.0, 1.0]) * rng.uniform(np.pi / 2, np.pi))
        return replace(base, start=start, bounds=base.bounds + np.array([-10, -10, 10, 10]) * s)
    return _first_solvable('reverse_start', seed, params, attempt)


# --- the families with walkers ---------------------------------------------------------
# Each walker crosses the straight way from start to goal once on its way (a path walker that
# turns back crosses it again), timed so that its reference point is on the way just when a
# car driving `car_speed` from the start gets there. Walkers do not see the static obstacles
# (they may walk through them) but never start or end on one, nor come near the start or goal.

# The random stream of the walkers, apart from the static world's: square_dynamic's obstacles
# are the square's of the same seed.
WALKER_STREAM = 1
# Walker draws per walker before an attempt gives up.
WALKER_DRAWS = 20


def _distance_to_course(point: np.ndarray, start: np.ndarray, end: np.ndarray, endless: bool) -> float:
    """Distance from a point to the segment start-end, or with `endless` to the ray from start through end."""
    course = end - start
    along = float((point - start) @ course / (course @ course))
    along = max(along, 0.0) if endless else min(max(along, 0.0), 1.0)
    return float(np.hypot(*(point - start - along * course)))


def _walker(rng, params: GeneratorParams, crossing: np.ndarray, way: np.ndarray, arrival: float,
            scenario: Scenario) -> Optional[MovingObstacle]:
    """Draw a walker that is at `crossing` on the car's way (unit direction `way`) `arrival` s into the run.

    It stands off the way at the start, walks at a constant velocity (on for ever) or along a
    path to beyond the way (there it stops, or turns back and forth); None when the draw comes
    near the start, the goal or a static obstacle.
    """
    s = params.scale
    radius = rng.uniform(params.walker_min_radius, params.walker_max_radius) * s
    speed = rng.uniform(params.walker_min_speed, params.walker_max_speed) * s
    skew = rng.uniform(-params.walker_max_skew, params.walker_max_skew) + (np.pi if rng.random() < 0.5 else 0.0)
    across = np.array([-way[1], way[0]])
    c, sn = np.cos(skew), np.sin(skew)
    heading = np.array([c * across[0] - sn * across[1], sn * across[0] + c * across[1]])
    approach = rng.uniform(params.walker_min_offset, params.walker_max_offset) * s
    delay = arrival - approach / speed
    if delay < 0:       # too far to get there in time: it starts nearer, at once
        approach, delay = speed * arrival, 0.0
    beyond = rng.uniform(params.walker_min_offset, params.walker_max_offset) * s
    start, end = crossing - approach * heading, crossing + beyond * heading
    kind = ('velocity', 'stop', 'reverse')[int(rng.integers(3))]
    shape = _random_obstacle(rng, start, radius, params.walker_polygon_fraction)
    shape = shape.translated(start - shape.centroid)       # its reference point walks through the crossing
    beside_way = params.footprint_width / 2 + params.margin + radius
    if min(approach, beyond) * abs(c) < beside_way:        # it must stand and stop off the way
        return None
    keep_off = params.endpoint_clearance * s + radius
    if min(_distance_to_course(p, start, end, kind == 'velocity') for p in (scenario.start[:2],
                                                                           scenario.goal[:2])) < keep_off:
        return None
    stands = [shape] if kind == 'velocity' else [shape, shape.translated(end - start)]
    if any(clearance(o.as_polygon(12), scenario.obstacles) < params.margin for o in stands):
        return None
    if kind == 'velocity':
        return MovingObstacle(shape, velocity=speed * heading, delay=delay)
    return MovingObstacle(shape, path=end[None], speed=speed, at_end=kind, delay=delay)


def _with_walkers(name: str, seed: int, params: GeneratorParams, scenario: Scenario, fewest: int,
                  most: int) -> Scenario:
    """Return the scenario with `fewest`-`most` walkers crossing its way, spread along it, from the seed."""
    way = scenario.goal[:2] - scenario.start[:2]
    length = float(np.hypot(*way))
    way = way / length
    for attempt in range(SOLVE_ATTEMPTS):
        rng = np.random.default_rng([seed, WALKER_STREAM, attempt])
        count = int(rng.integers(fewest, most + 1))
        walkers = []
        for k in range(count):
            # One stratum of the middle of the way each, so that they cross apart.
            along = length * (0.3 + 0.5 * (k + rng.uniform(0.2, 0.8)) / count)
            crossing = scenario.start[:2] + along * way
            walker = next((w for w in (_walker(rng, params, crossing, way, along / params.car_speed, scenario)
                                       for _ in range(WALKER_DRAWS)) if w is not None), None)
            if walker is None:
                break
            walkers.append(walker)
        if len(walkers) == count:
            return replace(scenario, name=f'{name}_{seed}', moving_obstacles=walkers)
    raise RuntimeError(f'{name}: no walkers placed for seed {seed} in {SOLVE_ATTEMPTS} attempts')


def generate_crossing(seed: int, params: GeneratorParams = GeneratorParams()) -> Scenario:
    """Generate the 40 m line with no static obstacles and 1-4 walkers crossing the car's way."""
    s = params.scale
    world = _line_world(params, 'crossing', [0.0, 0.0, 0.0], [40.0 * s, 0.0, 0.0], [])
    return _with_walkers('crossing', seed, params, world, params.crossing_min_walkers, params.crossing_max_walkers)


def generate_square_dynamic(seed: int, params: GeneratorParams = GeneratorParams()) -> Scenario:
    """Generate the square of the same seed (its obstacles, start and goal) with 1-3 walkers crossing its diagonal."""
    return _with_walkers('square_dynamic', seed, params, generate_square(seed, params), params.dynamic_min_walkers,
                         params.dynamic_max_walkers)


# Every scenario family by name: the paper's square, our line, the harder ones, those with walkers.
FAMILIES = {'square': generate_square, 'line': generate_line, 'line_large': generate_line_large,
            'dense': generate_dense, 'gap': generate_gap, 'trap': generate_trap,
            'reverse_start': generate_reverse_start, 'crossing': generate_crossing,
            'square_dynamic': generate_square_dynamic}
# The families without walkers: what the soak and `bench graph` drive by default (the stack does
# not predict motion yet).
STATIC_FAMILIES = tuple(name for name in FAMILIES if name not in ('crossing', 'square_dynamic'))


def make_scenario(spec: str, seed: int = 0, params: GeneratorParams = GeneratorParams()) -> Scenario:
    """Make a family's scenario (generated with the seed), an embedded one by name, or a YAML file's."""
    if spec in FAMILIES:
        return FAMILIES[spec](seed, params)
    return load_scenario(spec)
