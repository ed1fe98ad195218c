"""Points to occupancy: voxelising, ray extrusion, unknown space, bounds, the Poisson path and filtering."""

import numpy as np
import pytest

from md3d.errors import InputError
from md3d.perception.filtering import filter_pointmap, flying_pixels
from md3d.perception.occupancy import (
    GridConfig,
    extrude,
    grid_frame,
    occupancy_from_pointmap,
    unknown_space,
    voxelise,
)
from md3d.perception.pointmap import PointMap


def test_voxelise_matches_floor_indexing():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.2, 1.2, size=(500, 3))
    origin, vs, shape = np.zeros(3), 0.1, (10, 10, 10)
    grid = voxelise(pts, origin, vs, shape)
    idx = np.floor(pts / vs).astype(int)
    idx = idx[np.all((idx >= 0) & (idx < 10), axis=1)]
    expected = np.zeros(shape, bool)
    expected[tuple(idx.T)] = True
    np.testing.assert_array_equal(grid, expected)
    masked = voxelise(pts, origin, vs, shape, mask=np.zeros(len(pts), bool))
    assert not masked.any()


def test_extrude_fills_k_voxels_behind_along_the_ray():
    shape, vs = (8, 8, 16), 0.1
    origin = np.array([-0.4, -0.4, 0.0])
    surface = np.zeros(shape, bool)
    surface[4, 4, 5] = True  # on the optical axis: the ray is +z
    out = extrude(surface, origin, vs, k=3)
    np.testing.assert_array_equal(np.argwhere(out), [[4, 4, 5], [4, 4, 6], [4, 4, 7], [4, 4, 8]])
    assert extrude(surface, origin, vs, k=0).sum() == 1


def test_unknown_space_is_behind_the_surface_and_outside_the_view():
    K = np.array([[50.0, 0, 31.5], [0, 50.0, 31.5], [0, 0, 1]])
    depth = np.full((64, 64), 1.0, np.float32)  # a wall at z = 1 m filling the view
    origin, vs, shape = np.array([-0.2, -0.2, 0.5]), 0.05, (8, 8, 20)
    unk = unknown_space(depth, K, origin, vs, shape, behind=0.1)
    z = origin[2] + (np.arange(20) + 0.5) * vs
    assert not unk[4, 4, z < 1.0].any()  # seen free in front of the wall
    assert unk[4, 4, z > 1.1].all()  # hidden behind it
    depth[:, :32] = 0  # no depth on the left half: unknown at any distance
    assert unknown_space(depth, K, origin, vs, shape, 0.1)[0, 4, :].all()


def test_grid_frame_from_percentiles_and_given_bounds():
    rng = np.random.default_rng(1)
    pts = np.concatenate([rng.uniform(0, 1, (5000, 3)), [[100.0, 100.0, 100.0]]])  # one far outlier
    origin, vs = grid_frame(pts, (64, 64, 64), margin=0.1)
    assert vs < 1.3 / 64 and np.all(origin > -0.2)  # the outlier does not blow up the grid
    origin, vs = grid_frame(pts, (10, 20, 10), bounds=[[0, 0, 0], [1, 2, 1]])
    assert vs == pytest.approx(0.1)
    np.testing.assert_allclose(origin, [0, 0, 0])
    with pytest.raises(InputError, match="bounds"):
        grid_frame(pts, bounds=[[0, 0, 0], [0, 1, 1]])


def test_grid_config_rejects_unknown_keys_and_bad_values():
    assert GridConfig.from_any({"shape": [32, 32, 32]}).shape == (32, 32, 32)
    with pytest.raises(InputError, match="unknown key"):
        GridConfig.from_any({"resolution": 64})
    with pytest.raises(InputError, match="densify"):
        GridConfig.from_any({"densify": "nksr"})


def test_flying_pixels_at_a_depth_step_are_dropped():
    depth = np.full((20, 20), 1.0, np.float32)
    depth[:, 10:] = 2.0
    depth[:, 10] = 1.5  # a flying pixel column between foreground and background
    valid = np.ones_like(depth, bool)
    flying = flying_pixels(depth, valid, 0.03)
    assert flying[:, 9:12].all() and not flying[:, :8].any() and not flying[:, 13:].any()
    pm = PointMap.from_depth(depth, [20.0, 20.0, 9.5, 9.5], confidence=np.where(depth > 1.8, 0.5, 1.0))
    kept = filter_pointmap(pm, edge_threshold=None, min_confidence=0.8)
    assert kept[:, :10].all() and not kept[:, 11:].any()


def test_extrusion_and_poisson_both_thicken_a_box_shell(box_scene):
    pm = PointMap.from_depth(box_scene.depth, box_scene.K)
    valid = filter_pointmap(pm)
    bounds = [[-0.5, -0.8, 0.6], [0.5, 0.2, 2.2]]
    cfg = {"shape": [32, 32, 32], "bounds": bounds}
    shell = occupancy_from_pointmap(pm, valid, GridConfig.from_any({**cfg, "densify": "none"}))
    ext = occupancy_from_pointmap(pm, valid, GridConfig.from_any({**cfg, "extrude": 4}))
    poi = occupancy_from_pointmap(pm, valid, GridConfig.from_any({**cfg, "densify": "poisson", "poisson_depth": 6}))
    assert (ext.occupied >= shell.occupied).all() and ext.occupied.sum() > 2 * shell.occupied.sum()
    assert (poi.occupied >= shell.occupied).all() and poi.occupied.sum() > shell.occupied.sum()
    assert not (ext.unknown & ext.occupied).any()
    # The box's centre (inside, behind its visible faces) is filled by extrusion.
    ijk = np.floor((box_scene.box_centre - ext.origin) / ext.voxel_size).astype(int)
    assert ext.occupied[tuple(ijk)] and not shell.occupied[tuple(ijk)]
