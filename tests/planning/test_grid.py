"""OccupancyGrid: coordinates, voxelisation, dilation and the .npz round trip."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from md3d.errors import InputError
from md3d.planning import OccupancyGrid


def test_world_voxel_round_trip_and_contains():
    occ = np.zeros((4, 5, 6), dtype=bool)
    grid = OccupancyGrid(occ, origin=np.array([1.0, -2.0, 0.5]), voxel_size=0.1)
    assert grid.shape == (4, 5, 6)
    np.testing.assert_allclose(grid.voxel_to_world([0, 0, 0]), [1.05, -1.95, 0.55])
    pts = np.array([[1.01, -1.99, 0.51], [1.39, -1.51, 1.09]])
    np.testing.assert_allclose(grid.voxel_to_world(grid.world_to_voxel(pts)), pts)
    np.testing.assert_array_equal(grid.voxel_index(pts), [[0, 0, 0], [3, 4, 5]])
    assert grid.contains([1.2, -1.8, 0.8]) is True
    assert grid.contains([1.41, -1.8, 0.8]) is False
    assert grid.contains([np.nan, -1.8, 0.8]) is False
    np.testing.assert_array_equal(grid.contains(np.array([[1.2, -1.8, 0.8], [0.9, -1.8, 0.8]])), [True, False])


def test_from_points_robust_bounds_ignore_outliers_and_nan():
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 1, size=(5000, 3))
    pts[:3] = [[100, 100, 100], [-50, 0, 0], [np.nan, 0, 0]]
    grid = OccupancyGrid.from_points(pts, shape=(32, 32, 32), margin=0.1)
    lo, hi = grid.bounds
    assert (lo > -0.2).all() and (lo < 0.0).all()
    assert (hi > 1.0).all() and (hi < 1.3).all()
    assert grid.occupied.sum() > 1000
    # a point map (H, W, 3) works too, and given bounds are used as they are
    grid2 = OccupancyGrid.from_points(pts[3:].reshape(-1, 1, 3)[:4900].reshape(70, 70, 3),
                                      shape=16, bounds=([0, 0, 0], [1, 1, 1]))
    np.testing.assert_allclose(grid2.origin, 0)
    assert grid2.voxel_size == pytest.approx(1 / 16)
    assert grid2.occupied.mean() > 0.5


def test_from_points_places_each_point_in_its_voxel():
    pts = np.array([[0.05, 0.05, 0.05], [0.95, 0.55, 0.25]])
    grid = OccupancyGrid.from_points(pts, shape=(10, 10, 10), bounds=([0, 0, 0], [1, 1, 1]))
    assert set(map(tuple, np.argwhere(grid.occupied))) == {(0, 0, 0), (9, 5, 2)}


@pytest.mark.slow
def test_dilate_is_a_euclidean_ball():
    occ = np.zeros((15, 15, 15), dtype=bool)
    occ[7, 7, 7] = True
    grown = OccupancyGrid(occ, np.zeros(3), 1.0).dilate(2.5).occupied
    ii, jj, kk = np.indices(occ.shape)
    np.testing.assert_array_equal(grown, (ii - 7) ** 2 + (jj - 7) ** 2 + (kk - 7) ** 2 <= 6.25)
    rng = np.random.default_rng(1)
    occ = rng.random((12, 13, 14)) < 0.05
    expected = ndimage.distance_transform_edt(~occ) <= 1.5
    np.testing.assert_array_equal(OccupancyGrid(occ, np.zeros(3), 1.0).dilate(1.5).occupied, expected)


def test_save_load_round_trip_with_extras(tmp_path):
    rng = np.random.default_rng(2)
    occ = rng.random((6, 7, 8)) < 0.3
    unknown = rng.random((6, 7, 8)) < 0.1
    grid = OccupancyGrid(occ, np.array([0.1, 0.2, 0.3]), 0.05, extras={"unknown": unknown})
    path = grid.save(tmp_path / "occ.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["occ.npz"]
    with np.load(path) as data:
        assert {"occupied", "origin", "voxel_size", "unknown"} <= set(data.files)
    back = OccupancyGrid.load(path)
    np.testing.assert_array_equal(back.occupied, occ)
    np.testing.assert_array_equal(back.origin, grid.origin)
    assert back.voxel_size == grid.voxel_size
    np.testing.assert_array_equal(back.extras["unknown"], unknown)


def test_bad_inputs_raise_input_errors(tmp_path):
    with pytest.raises(InputError, match="occupied"):
        OccupancyGrid(np.zeros((4, 4)), np.zeros(3), 1.0)
    with pytest.raises(InputError, match="voxel_size"):
        OccupancyGrid(np.zeros((4, 4, 4), bool), np.zeros(3), 0.0)
    with pytest.raises(InputError, match="origin"):
        OccupancyGrid(np.zeros((4, 4, 4), bool), [0, np.nan, 0], 1.0)
    with pytest.raises(InputError, match="points"):
        OccupancyGrid.from_points(np.zeros((10, 2)))
    with pytest.raises(InputError, match="bounds"):
        OccupancyGrid.from_points(np.zeros((10, 3)), bounds=([0, 0, 0], [1, 0, 1]))
    with pytest.raises(FileNotFoundError):
        OccupancyGrid.load(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(InputError, match="missing arrays"):
        OccupancyGrid.load(tmp_path / "other.npz")
