import numpy as np
import pytest

from nmpcb_common.geometry import Circle, ConvexPolygon
from nmpcb_planner.grid import GridParams, SceneFrame, rasterize

PARAMS = GridParams()


def _centres(frame_length: float):
    """Cell centres (world units, frame along +x from the origin) of the default window."""
    size = PARAMS.cell_size * frame_length
    x = (PARAMS.x_min + (np.arange(PARAMS.cells) + 0.5) * PARAMS.cell_size) * frame_length
    y = (-PARAMS.extent / 2 + (np.arange(PARAMS.cells) + 0.5) * PARAMS.cell_size) * frame_length
    return np.meshgrid(x, y), size


def test_empty_map_is_all_free():
    grid = rasterize([], SceneFrame([0, 0], [10, 0], 1e-3))
    assert grid.shape == (50, 50) and grid.dtype == np.float32 and not grid.any()


def test_box_fills_the_cells_whose_centres_lie_within_half_a_cell():
    box = ConvexPolygon(np.array([[2.05, -0.5], [3.1, -0.5], [3.1, 0.5], [2.05, 0.5]]))
    grid = rasterize([box], SceneFrame([0, 0], [10, 0], 1e-3))
    (px, py), size = _centres(10.0)
    half = size / 2
    expected = (px >= 2.05 - half) & (px <= 3.1 + half) & (np.abs(py) <= 0.5 + half)
    assert np.array_equal(grid.astype(bool), expected)


def test_circle_fills_a_disc_of_its_radius_plus_half_a_cell():
    grid = rasterize([Circle([5.0, 1.0], 1.0)], SceneFrame([0, 0], [10, 0], 1e-3))
    (px, py), size = _centres(10.0)
    expected = np.hypot(px - 5.0, py - 1.0) <= 1.0 + size / 2
    assert np.array_equal(grid.astype(bool), expected)
    # Row i runs along y, column j along x: the disc's centre cell is row (1 + 7.5) / 0.3.
    assert grid[int((1.0 + 7.5) / 0.3), int((5.0 + 2.5) / 0.3)] == 1.0


def test_obstacles_outside_the_window_are_left_out():
    far = [Circle([-20.0, 0.0], 2.0), Circle([5.0, 30.0], 2.0)]
    assert not rasterize(far, SceneFrame([0, 0], [10, 0], 1e-3)).any()


@pytest.mark.parametrize('scale, heading', [(0.1, 0.0), (1.0, np.pi / 2), (3.0, -2.0)])
def test_same_numbers_at_any_scale_and_orientation(scale, heading):
    """The scene frame: moving, turning or shrinking the whole problem changes nothing."""
    obstacles = [Circle([4.0, 2.0], 1.2),
                 ConvexPolygon(np.array([[6.0, -3.0], [8.0, -2.5], [7.0, -1.0]]))]
    reference = rasterize(obstacles, SceneFrame([0, 0], [10, 0], 1e-3))
    c, s = np.cos(heading), np.sin(heading)
    rotation = np.array([[c, -s], [s, c]])
    offset = np.array([30.0, -7.0])

    def move(p):
        return scale * (np.asarray(p) @ rotation.T) + offset

    moved = [Circle(move(obstacles[0].center), scale * 1.2), ConvexPolygon(move(obstacles[1].vertices))]
    frame = SceneFrame(move([0.0, 0.0]), move([10.0, 0.0]), 1e-3)
    assert reference.sum() > 20
    # Cells whose centres sit exactly on an obstacle's grown edge may flip by rounding.
    assert np.sum(rasterize(moved, frame) != reference) <= 2


def test_scene_features_round_trip():
    frame = SceneFrame([3.0, 4.0], [13.0, 14.0], 1e-3)
    poses = np.array([[3.0, 4.0, 0.3], [13.0, 14.0, -2.0], [8.0, 1.0, 3.0]])
    features = frame.poses_to_features(poses)
    assert np.allclose(features[1, :2], [1.0, 0.0])
    back = frame.features_to_poses(features)
    assert np.allclose(back[:, :2], poses[:, :2])
    assert np.allclose(np.angle(np.exp(1j * (back[:, 2] - poses[:, 2]))), 0.0)
