"""Moving obstacles: a velocity per tracked object, no ghosts behind walkers, static worlds stay static.

Scans are nmpcb_sim's LiDAR over a world rebuilt at each scan with the walker where it is then.
"""
import math
from dataclasses import replace

import numpy as np
import pytest
from perception_synthetic import synthetic_scan, wall

from nmpcb_common.geometry import Circle, ConvexPolygon
from nmpcb_evaluation.recorded import replay
from nmpcb_perception.params import PerceptionParams
from nmpcb_perception.pipeline import ScanToPolygons
from nmpcb_perception.tracking import TrackingParams

DT = 0.1                      # s between scans
WALKER_RADIUS = 0.25          # m
WALKER_VELOCITY = np.array([0.0, 1.2])   # m/s: 0.12 m per scan
PARAMS = replace(PerceptionParams(), range_noise=0.06)
NOISE = 0.02                  # m, half-width of the uniform range noise
SETTLED = 10                  # scans after which the velocity must be within VELOCITY_ERROR
VELOCITY_ERROR = 0.15         # m/s


class Drive:
    """Feeds the core a scan of the world, seen from the car's pose, per call."""

    def __init__(self, params=PARAMS, **scan):
        self.core = ScanToPolygons(params)
        self.scan = scan
        self.k = 0

    def look(self, world, pose=(0.0, 0.0, 0.0)):
        t = self.k * DT
        self.core.add_odometry(t, *pose)
        result = self.core.process(synthetic_scan(world, laser_pose=pose, stamp=t, noise=NOISE,
                                                  rng=np.random.default_rng(self.k), **self.scan))
        assert result.rejected is None
        self.k += 1
        return result


def near(result, centre, radius):
    """Return the ids of published polygons with a vertex within radius of centre."""
    return {o.id for o in result.obstacles if np.min(np.hypot(*(o.vertices - centre).T)) <= radius}


def rows_of(result, ids):
    keep = np.isin(result.tracks.ids, list(ids))
    return result.tracks.velocities[keep], result.tracks.covariances[keep], result.tracks.moving[keep]


@pytest.mark.parametrize('car_speed', [0.0, 2.0], ids=['car-still', 'car-driving'])
def test_a_walker_crossing_in_front_gets_its_velocity_within_a_bound(car_speed):
    """The walker keeps 4 m ahead of the car (in odom it walks diagonally when the car drives)."""
    drive = Drive()
    back = wall(12.0, -6.0, 20.0, 6.0)
    velocity = WALKER_VELOCITY + [car_speed, 0.0]
    errors, flagged, carried = [], [], []
    previous = set()
    for k in range(40):
        walker = np.array([4.0, -2.4]) + velocity * k * DT
        result = drive.look([Circle(walker, WALKER_RADIUS), back], (car_speed * k * DT, 0.0, 0.0))
        ids = near(result, walker, WALKER_RADIUS + 0.1)
        assert ids, 'the walker is seen'
        if previous:
            carried.append(bool(ids & previous))
        previous = ids
        velocities, covariances, moving = rows_of(result, ids)
        if k >= SETTLED:
            assert len(velocities), f'scan {k}: no velocity for the walker'
            error = np.hypot(*(velocities - velocity).T)
            errors.append(np.max(error))
            flagged.append(moving.all())
            # The covariance is honest: the error is within three standard deviations.
            assert np.all(error <= 3 * np.sqrt(np.trace(covariances, axis1=1, axis2=2)))
    assert max(errors) <= VELOCITY_ERROR, max(errors)
    assert all(flagged)
    # One of its polygons' ids at least goes on from each scan to the next.
    assert np.mean(carried) >= 0.8


def ghosts(result, truth, tolerance):
    """Return the published polygons none of whose vertices lie within tolerance of a true obstacle."""
    found = []
    for o in result.obstacles:
        gap = np.min([np.min(t.signed_distance(o.vertices)) for t in truth])
        if gap > tolerance:
            found.append(o)
    return found


def ghost_count(params, start, velocity, fov, beams, world=(), scans=60):
    """Return the most published polygons in any scan that lie where nothing is.

    Nothing: farther than two range noises from the world and from the walker now and one and
    two scans ago (a polygon may lag its walker by as much).
    """
    drive = Drive(params, fov=fov, beams=beams)
    trail, worst = [], 0
    for k in range(scans):
        walker = np.asarray(start) + np.asarray(velocity) * k * DT
        result = drive.look([Circle(walker, WALKER_RADIUS), *world])
        trail.append(walker)
        truth = [*world, *(Circle(w, WALKER_RADIUS) for w in trail[-3:])]
        worst = max(worst, len(ghosts(result, truth, 2 * PARAMS.range_noise)))
    return worst


UNTRACKED = replace(PARAMS, tracking=replace(PARAMS.tracking, enabled=False))


def test_no_ghost_stays_behind_a_walker_crossing_in_front():
    back = [wall(9.0, -6.0, 9.0, 6.0)]
    assert ghost_count(PARAMS, (4.0, -3.0), WALKER_VELOCITY, 2 * math.pi, 720, back) == 0


def test_no_ghost_stays_where_a_walker_left_the_field_of_view():
    """A 180-degree laser: the walker crosses and walks out of view past the car's left.

    Without tracking the memory keeps its last returns, out of view, as a ghost for persistence_time.
    """
    start, velocity = (3.0, -1.5), (-0.9, 0.8)
    assert ghost_count(PARAMS, start, velocity, math.pi, 361) == 0
    assert ghost_count(UNTRACKED, start, velocity, math.pi, 361) > 0


def static_world(seed=1):
    """Corridor walls with a gap, and boxes and posts on either side of the car's way."""
    rng = np.random.default_rng(seed)
    world = [wall(-5, -4, 40, -4), wall(-5, 4, 12, 4), wall(14, 4, 40, 4)]
    for x in range(2, 36, 3):
        y = rng.uniform(1.2, 3.0) * rng.choice([-1, 1])
        if rng.random() < 0.5:
            world.append(ConvexPolygon.rectangle(x, y, rng.uniform(0.3, 1.0), rng.uniform(0.3, 1.0),
                                                 rng.uniform(0, 3)))
        else:
            world.append(Circle(np.array([x, y]), rng.uniform(0.15, 0.4)))
    return world


@pytest.mark.parametrize('fov', [2 * math.pi, math.pi], ids=['360', '180'])
@pytest.mark.parametrize('speed', [1.0, 3.0, 5.0])
def test_nothing_moves_in_a_static_world_the_car_drives_past(fov, speed):
    """Partial views shift what is seen of a box or a wall as the car passes: none of it is moving."""
    world = static_world()
    drive = Drive(fov=fov, beams=720 if fov > 4 else 361)
    rows = moving = 0
    for k in range(int(30.0 / speed / DT)):
        t = k * DT
        result = drive.look(world, (speed * t, 0.3 * math.sin(0.5 * t), 0.05 * math.sin(t)))
        rows += len(result.tracks.ids)
        moving += int(result.tracks.moving.sum())
    assert rows > 300
    assert moving == 0


def test_real_sick_scans_of_a_building_are_rarely_moving(sick):
    """The robot drives through a building: false moving flags are rare (at most 1 scan in 200)."""
    scans_flagged = rows = 0
    for _, result in replay(sick, ScanToPolygons(PerceptionParams())):
        rows += len(result.tracks.ids)
        scans_flagged += bool(result.tracks.moving.any())
    assert rows > 5000
    assert scans_flagged <= len(sick.scans) / 200


def test_tracking_off_publishes_no_velocities_and_time_going_back_starts_afresh():
    off = Drive(UNTRACKED)
    on = Drive()
    for k in range(5):
        walker = Circle(np.array([4.0, -2.0]) + WALKER_VELOCITY * k * DT, WALKER_RADIUS)
        assert len(off.look([walker]).tracks.ids) == 0
        tracked = on.look([walker])
    assert len(tracked.tracks.ids) and len(on.core.tracker)
    on.core.poses.clear()
    on.core.add_odometry(-1.0, 0.0, 0.0, 0.0)
    again = on.core.process(synthetic_scan([walker], stamp=-1.0))
    assert again.rejected is None and len(again.tracks.ids) == 0, 'a new track has no velocity yet'


def test_the_tracking_parameters_are_checked():
    with pytest.raises(ValueError, match='static_speed'):
        TrackingParams(static_speed=1.0, moving_speed=0.5)
    with pytest.raises(ValueError, match='measurement_noise'):
        TrackingParams(measurement_noise=0.0)
