"""The A* search's clearance field, measured near each obstacle only, finds what the full field finds."""
import numpy as np
import pytest

from nmpcb_common.geometry import Circle, ConvexPolygon
from nmpcb_common.search import SearchParams, clearance_field, grid_path
from nmpcb_sim.generators import generate_dense, generate_gap, generate_trap


def test_the_field_within_reach_is_exact_and_beyond_it_no_nearer():
    obstacles = [Circle(np.array([2.0, 1.0]), 1.5), ConvexPolygon(np.array([[6.0, -2.0], [9.0, -2.0], [7.0, 3.0]]))]
    xs, ys = np.linspace(-10, 20, 61), np.linspace(-12, 14, 53)
    full = clearance_field(obstacles, xs, ys)
    near = clearance_field(obstacles, xs, ys, reach=2.5)
    within = full < 2.5
    assert within.any() and (~within).any()
    assert np.array_equal(near[within], full[within])
    assert np.all(near[~within] >= 2.5)
    # Points in no obstacle's window are not measured at all.
    assert np.isinf(near[0, 0]) and np.isfinite(full[0, 0])


@pytest.mark.parametrize('world', [generate_dense(3), generate_gap(5), generate_trap(7)], ids=lambda w: w.name)
def test_a_search_on_the_cut_field_finds_the_path_of_the_full_field(world, monkeypatch):
    import nmpcb_common.search as search
    params = SearchParams(resolution=0.5, inflation=1.3, preferred_clearance=2.3)
    cut = grid_path(world.start, world.goal, world.obstacles, world.bounds, params, turn_radius=3.0, forward=True)
    full_field = search.clearance_field
    monkeypatch.setattr(search, 'clearance_field', lambda obstacles, xs, ys, reach: full_field(obstacles, xs, ys))
    full = grid_path(world.start, world.goal, world.obstacles, world.bounds, params, turn_radius=3.0, forward=True)
    assert cut is not None and np.array_equal(cut, full)
