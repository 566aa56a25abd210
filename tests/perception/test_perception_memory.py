"""Persistence: obstacles outlive the field of view and occlusion for a while.

They go when a beam sees through them, keep their ids, and the nearest ones are sent first.
"""
import math
from dataclasses import replace

import numpy as np
from perception_synthetic import synthetic_scan, wall

from nmpcb_common.geometry import ConvexPolygon
from nmpcb_perception.params import PerceptionParams
from nmpcb_perception.pipeline import ScanToPolygons

# A SICK-like laser: 180 degrees ahead.
HALF_VIEW = dict(fov=math.pi, beams=361)
PARAMS = replace(PerceptionParams(), persistence_time=2.0, persistence_radius=8.0)
BOX = ConvexPolygon.rectangle(3.0, 0.0, 0.6, 0.6)


class Robot:
    """Drives the core with odometry and a scan per call."""

    def __init__(self, params=PARAMS):
        self.core = ScanToPolygons(params)
        self.t = 0.0

    def look(self, obstacles, x=0.0, y=0.0, yaw=0.0, dt=0.1, **scan):
        self.t += dt
        self.core.add_odometry(self.t, x, y, yaw)
        result = self.core.process(synthetic_scan(obstacles, laser_pose=(x, y, yaw), stamp=self.t,
                                                  **{**HALF_VIEW, **scan}))
        assert result.rejected is None
        return result


def ids_holding(result, point):
    return {o.id for o in result.obstacles if o.polygon.signed_distance(np.asarray(point))[0] <= 1e-9}


def box_ids(result):
    return {o.id for o in result.obstacles if np.all(BOX.signed_distance(o.vertices) <= 0.05)}


def test_an_obstacle_out_of_view_is_kept_with_its_ids_until_it_is_too_old():
    robot = Robot()
    seen = box_ids(robot.look([BOX]))
    assert seen
    # Turn round: the box is behind the laser now.
    behind = robot.look([BOX], yaw=math.pi)
    assert box_ids(behind) == seen
    assert all(o.last_seen < robot.t for o in behind.obstacles)
    for _ in range(int(PARAMS.persistence_time / 0.1) - 2):
        assert box_ids(robot.look([BOX], yaw=math.pi)) == seen
    for _ in range(3):
        late = robot.look([BOX], yaw=math.pi)
    assert box_ids(late) == set()


def test_an_obstacle_farther_than_the_persistence_radius_is_forgotten():
    robot = Robot()
    assert box_ids(robot.look([BOX]))
    assert box_ids(robot.look([BOX], yaw=math.pi))
    assert box_ids(robot.look([BOX], x=-PARAMS.persistence_radius, yaw=math.pi)) == set()


def test_an_occluded_obstacle_is_kept_and_one_seen_through_is_dropped_at_once():
    back_wall = wall(6.0, -3.0, 6.0, 3.0)
    screen = ConvexPolygon.rectangle(4.0, 0.0, 0.2, 8.0)
    robot = Robot()
    first = robot.look([BOX, back_wall])
    wall_ids = ids_holding(first, (5.9 + 0.02, 2.0))
    assert wall_ids and box_ids(first)
    # A screen between the box and the wall hides the wall; the box is still seen in front.
    hidden = robot.look([BOX, back_wall, screen])
    assert ids_holding(hidden, (5.9 + 0.02, 2.0)) == wall_ids
    # The box goes; the beams now pass where it was and end on the screen: it must go too.
    cleared = robot.look([back_wall, screen])
    assert box_ids(cleared) == set()
    assert ids_holding(cleared, (5.9 + 0.02, 2.0)) == wall_ids


def test_an_obstacle_seen_again_keeps_its_id_as_the_robot_moves():
    robot = Robot()
    first = box_ids(robot.look([BOX]))
    for step in range(1, 10):
        assert box_ids(robot.look([BOX], x=0.05 * step, y=0.02 * step)) == first


def test_a_wall_followed_past_the_edge_of_the_view_stays_one_polygon():
    side_wall = wall(-10.0, 1.5, 10.0, 1.5)
    robot = Robot()
    for step in range(15):
        result = robot.look([side_wall], x=0.1 * step)
    probe_behind, probe_ahead = (0.3, 1.4 + 0.02), (3.0, 1.4 + 0.02)
    behind, ahead = ids_holding(result, probe_behind), ids_holding(result, probe_ahead)
    assert behind and behind == ahead
    assert len(result.obstacles) == 1


def test_only_the_nearest_polygons_are_sent():
    spots = ((2.0, 1.0), (4.0, -2.0), (6.0, 2.0), (7.0, -1.0))
    posts = [ConvexPolygon.rectangle(x, y, 0.3, 0.3) for x, y in spots]
    result = Robot(replace(PARAMS, max_polygons=2)).look(posts)
    assert result.total > 2 and len(result.obstacles) == 2
    nearest = min(posts, key=lambda p: np.hypot(*p.centroid))
    assert all(np.all(nearest.signed_distance(o.vertices) <= 0.05) for o in result.obstacles)


def test_time_going_backwards_forgets_what_was_remembered():
    robot = Robot()
    assert box_ids(robot.look([BOX]))
    robot.core.poses.clear()
    robot.t = -1.0
    assert box_ids(robot.look([BOX], yaw=math.pi)) == set()
