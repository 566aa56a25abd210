import numpy as np
import pytest

from nmpcb_common.geometry import (
    Circle,
    ConvexPolygon,
    clearance,
    convex_hull,
    convex_polygons,
    polygon_distance,
    polygons_intersect,
    segment_distance,
    wrap_angle,
)

SQUARE = ConvexPolygon([[0, 0], [2, 0], [2, 2], [0, 2]])


def test_halfspaces_describe_the_polygon():
    assert np.allclose(np.linalg.norm(SQUARE.A, axis=1), 1.0)
    inside = np.array([[1.0, 1.0], [0.1, 1.9]])
    outside = np.array([[3.0, 1.0], [-0.1, 1.0]])
    assert np.all(inside @ SQUARE.A.T <= SQUARE.b)
    assert np.all(np.any(outside @ SQUARE.A.T > SQUARE.b, axis=1))


def test_clockwise_vertices_are_reordered_and_concave_ones_refused():
    cw = ConvexPolygon([[0, 0], [0, 2], [2, 2], [2, 0]])
    assert np.all(cw.A @ [1, 1] < cw.b)
    assert cw.signed_distance([[3, 1]])[0] == pytest.approx(1.0)
    with pytest.raises(ValueError):
        ConvexPolygon([[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]])
    with pytest.raises(ValueError):
        ConvexPolygon([[0, 0], [1, np.nan], [0, 1]])


def test_signed_distance_matches_hand_computed_values():
    d = SQUARE.signed_distance([[3, 1], [3, 3], [1, 1], [1, 1.5], [-1, -1]])
    assert np.allclose(d, [1.0, np.sqrt(2), -1.0, -0.5, np.sqrt(2)])


def test_closest_points():
    assert np.allclose(SQUARE.closest_points([[3, 1], [3, 3], [1, 1]]), [[2, 1], [2, 2], [1, 1]])


def test_circle_distance_and_circumscribed_polygon_covers_it():
    c = Circle([0, 0], 1.0)
    assert np.allclose(c.signed_distance([[2, 0], [0, 0]]), [1.0, -1.0])
    poly = c.as_polygon(8)
    angles = np.linspace(0, 2 * np.pi, 100)
    rim = np.column_stack([np.cos(angles), np.sin(angles)])
    assert np.all(poly.signed_distance(rim) <= 1e-9)


def test_polygon_distances_and_intersection():
    other = ConvexPolygon([[3, 0], [4, 0], [4, 1], [3, 1]])
    assert polygon_distance(SQUARE, other) == pytest.approx(1.0)
    assert not polygons_intersect(SQUARE, other)
    overlapping = ConvexPolygon([[1, 1], [3, 1], [3, 3], [1, 3]])
    assert polygons_intersect(SQUARE, overlapping)
    assert polygon_distance(SQUARE, overlapping) == 0.0
    assert polygon_distance(SQUARE, Circle([4, 1], 1.0)) == pytest.approx(1.0)
    assert clearance(SQUARE, []) == float('inf')
    assert clearance(SQUARE, [other, Circle([1, 5], 1.0)]) == pytest.approx(1.0)


def test_a_polygon_clipped_by_halfspaces_keeps_what_lies_inside_all_of_them():
    # x <= 1 and y <= 1.5 keep [0, 1] x [0, 1.5]; a zero row (a padded facet) bounds nothing.
    A = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    kept = SQUARE.clipped(A, np.array([1.0, 1.5, -5.0]))
    np.testing.assert_allclose(sorted(map(tuple, kept.vertices)), [(0, 0), (0, 1.5), (1, 0), (1, 1.5)], atol=1e-12)
    untouched = SQUARE.clipped(A[:1], np.array([5.0]))
    assert sorted(map(tuple, untouched.vertices)) == sorted(map(tuple, SQUARE.vertices))
    assert SQUARE.clipped(A[:1], np.array([-1.0])) is None           # wholly outside x <= -1


def test_segment_distance_is_the_least_distance_of_its_points():
    rng = np.random.default_rng(3)
    for _ in range(200):
        polygon = ConvexPolygon.from_points(rng.uniform(-2, 2, (int(rng.integers(3, 9)), 2)))
        start, end = rng.uniform(-5, 5, (2, 2))
        along = start + np.linspace(0, 1, 4001)[:, None] * (end - start)
        sampled = max(polygon.signed_distance(along).min(), 0.0)
        assert segment_distance(start, end, polygon) == pytest.approx(sampled, abs=2e-3)
    assert segment_distance([3.0, 1.0], [3.0, 1.0], SQUARE) == pytest.approx(1.0)    # a point
    assert segment_distance([-1.0, 1.0], [3.0, 1.0], SQUARE) == 0.0                  # through it


def test_hull_and_wrap():
    pts = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [0.5, 0]])
    assert len(convex_hull(pts)) == 4
    assert np.isclose(wrap_angle(3 * np.pi), -np.pi)


def _outline_cases(rng):
    """Vertex runs of every kind the constructor meets: convex both ways round, and broken ones."""
    for _ in range(200):
        n = int(rng.integers(0, 9))
        angles = np.sort(rng.uniform(0, 2 * np.pi, n))
        v = rng.uniform(-10, 10, 2) + rng.uniform(0.01, 3) * np.column_stack([np.cos(angles), np.sin(angles)])
        kind = rng.integers(0, 6)
        if kind == 1:
            v = v[::-1]                                     # clockwise
        elif kind == 2 and n:
            v[rng.integers(0, n)] = np.nan
        elif kind == 3 and n > 1:
            v[1] = v[0]                                     # a zero-length edge
        elif kind == 4 and n > 3:
            v[[0, 2]] = v[[2, 0]]                           # crossed: not convex
        yield v


def test_polygons_built_together_are_those_the_constructor_builds_or_refuses():
    outlines = list(_outline_cases(np.random.default_rng(7)))
    built = convex_polygons(np.vstack(outlines), [len(v) for v in outlines])
    refused = 0
    for v, polygon in zip(outlines, built):
        try:
            expected = ConvexPolygon(v)
        except ValueError:
            assert polygon is None
            refused += 1
            continue
        assert polygon is not None
        for field in ('vertices', 'edges', 'A', 'b'):
            np.testing.assert_allclose(getattr(polygon, field), getattr(expected, field), rtol=0, atol=1e-12)
        np.testing.assert_allclose(polygon.signed_distance([[0.0, 0.0], [5.0, 5.0]]),
                                   expected.signed_distance([[0.0, 0.0], [5.0, 5.0]]), atol=1e-12)
    assert 30 < refused < 170, 'the cases cover both outcomes'
    assert convex_polygons(np.zeros((0, 2)), []) == []
