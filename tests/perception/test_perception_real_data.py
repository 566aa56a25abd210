"""Perception on every scan of two real recordings.

The recordings are SICK LMS with corrected odometry and Hokuyo URG without odometry: polygons
hug the returns, never cover the free space in front of them, stay valid convex polygons, and
their number is stable while the robot stands nearly still.
"""
from dataclasses import replace

import numpy as np
import pytest
from perception_checks import TOUCH, PolygonSet
from perception_synthetic import rays_in_odom

from nmpcb_common.geometry import ConvexPolygon
from nmpcb_evaluation.recorded import replay
from nmpcb_perception.params import PerceptionParams
from nmpcb_perception.pipeline import ScanToPolygons

# Stated tolerances: every return within range_noise + COVER_SLACK of a polygon boundary; each
# ray free of polygons up to FREE_SLACK short of its return.
COVER_SLACK = 0.001   # m
FREE_SLACK = 0.001    # m
SAMPLE_STEP = 0.05    # m between ray samples in the cross-check with nmpcb_common.geometry
CROSS_CHECK_EVERY = 200

UNCAPPED = replace(PerceptionParams(), max_polygons=1_000_000)
SICK_PARAMS = UNCAPPED
# No odometry and a moving sensor: a fixed sensor without memory is the honest setting; with
# a memory fed wrong poses, the free-space guarantee must still hold.
HOKUYO_PARAMS = replace(UNCAPPED, fixed_sensor=True, persistence_time=0.0)
HOKUYO_WITH_MEMORY = replace(UNCAPPED, fixed_sensor=True, persistence_time=1.0)


def audit(recording, params):
    """Run the core over the recording and check every scan; returns the results and findings."""
    core = ScanToPolygons(params)
    findings = {'rejected': [], 'invalid': [], 'uncovered': [], 'crossed': [], 'cross_check': []}
    results = []
    worst_cover = 0.0
    for i, (scan, result) in enumerate(replay(recording, core)):
        results.append(result)
        if result.rejected:
            findings['rejected'].append((i, result.rejected))
            continue
        polygons = [o.vertices for o in result.obstacles]
        shapes = PolygonSet(polygons)
        if len(shapes.invalid()):
            findings['invalid'].append(i)
        directions, ranges = rays_in_odom(scan, result.laser_pose)
        origin = result.laser_pose[:2]
        returns = origin + ranges[:, None] * directions
        cover = shapes.boundary_distance(returns, within=params.range_noise + COVER_SLACK)
        if np.any(cover > params.range_noise + COVER_SLACK):
            findings['uncovered'].append((i, int(np.sum(np.isinf(cover)))))
        worst_cover = max(worst_cover, float(np.max(cover, initial=0.0)))
        crossed = shapes.crossed_by(origin, directions, ranges - FREE_SLACK)
        if crossed.any():
            findings['crossed'].append((i, int(crossed.sum())))
        if i % CROSS_CHECK_EVERY == 0:
            findings['cross_check'] += cross_check(i, result, returns, origin, directions, ranges, params)
    return results, findings, worst_cover


def cross_check(i, result, returns, origin, directions, ranges, params):
    """Check the same two properties through the shared ConvexPolygon, with sampled rays."""
    polygons = [o.polygon for o in result.obstacles]
    problems = []
    nearest = np.min([np.abs(p.signed_distance(returns)) for p in polygons], axis=0)
    if np.any(nearest > params.range_noise + COVER_SLACK):
        problems.append((i, 'uncovered'))
    steps = np.arange(0.0, ranges.max(), SAMPLE_STEP)
    along = steps[None, :] * np.ones((len(ranges), 1))
    short = along < (ranges - FREE_SLACK)[:, None]
    samples = origin + (along[..., None] * directions[:, None, :])[short]
    for p in polygons:
        lo, hi = p.vertices.min(axis=0), p.vertices.max(axis=0)
        near = samples[np.all((samples >= lo) & (samples <= hi), axis=1)]
        if len(near) and np.any(p.signed_distance(near) < -TOUCH):
            problems.append((i, 'sample inside a polygon'))
            break
    return problems


def assert_clean(findings):
    for key, found in findings.items():
        assert not found, f'{key}: {len(found)} scans, first {found[:5]}'


@pytest.fixture(scope='module')
def sick_audit(sick):
    return audit(sick, SICK_PARAMS)


def test_every_sick_scan_is_covered_and_leaves_free_space_free(sick, sick_audit):
    results, findings, worst = sick_audit
    assert len(results) == len(sick.scans) == 2000
    assert_clean(findings)
    assert worst <= SICK_PARAMS.range_noise + COVER_SLACK
    # The SICK LMS's noise across surfaces, as the scans measure it: about a centimetre.
    assert 0.005 <= np.median([r.noise for r in results]) <= 0.015


@pytest.mark.parametrize('params', [HOKUYO_PARAMS, HOKUYO_WITH_MEMORY], ids=['no-memory', 'memory'])
def test_every_hokuyo_scan_is_covered_and_leaves_free_space_free(hokuyo, params):
    results, findings, worst = audit(hokuyo, params)
    assert len(results) == len(hokuyo.scans) == 360
    assert_clean(findings)
    # Readings of 0.0 mean "invalid" in this recording: they are dropped, never a polygon.
    assert sum(r.dropped['below_range_min'] for r in results) > 0


def nearly_still(results, step=0.03, turn=0.01):
    """Return the scans taken within `step` metres and `turn` radians of the previous one."""
    pose = np.array([r.laser_pose for r in results])
    moved = np.hypot(*np.diff(pose[:, :2], axis=0).T)
    turned = np.abs(np.diff(np.unwrap(pose[:, 2])))
    return np.flatnonzero((moved < step) & (turned < turn)) + 1


def test_polygon_count_is_stable_while_the_sick_robot_stands_nearly_still(sick_audit):
    """Stable: the polygons' number and ids hold between nearly still scans.

    Between consecutive scans taken within 3 cm and 0.01 rad of each other in this static
    building, the polygons from the scan change in number by at most max(3, 20 %), all polygons
    (with the remembered ones) by at most max(5, 30 %), and most ids carry over.
    """
    results, _, _ = sick_audit
    still = nearly_still(results)
    assert len(still) >= 50
    pieces = np.array([r.pieces for r in results])
    total = np.array([r.total for r in results])
    assert np.all(np.abs(pieces[still] - pieces[still - 1]) <= np.maximum(3, 0.2 * pieces[still - 1]))
    assert np.all(np.abs(total[still] - total[still - 1]) <= np.maximum(5, 0.3 * total[still - 1]))
    ids = [{o.id for o in r.obstacles} for r in results]
    carried = [len(ids[k] & ids[k - 1]) / len(ids[k - 1]) for k in still]
    assert np.median(carried) >= 0.75


def test_polygon_count_changes_smoothly_while_the_sick_robot_drives(sick_audit):
    results, _, _ = sick_audit
    pieces = np.array([r.pieces for r in results])
    change = np.abs(np.diff(pieces)) / np.maximum(pieces[:-1], 1)
    assert np.percentile(change, 95) <= 0.25


def test_cross_check_uses_the_shared_polygon_class(sick_audit):
    """The audit's own geometry agrees with nmpcb_common.geometry on the scans it samples."""
    results, findings, _ = sick_audit
    assert findings['cross_check'] == []
    sample = results[CROSS_CHECK_EVERY]
    assert all(isinstance(o.polygon, ConvexPolygon) for o in sample.obstacles)
