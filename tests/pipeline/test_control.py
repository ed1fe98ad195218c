"""Control levels: trajectory files are used unchanged; the object follows the relatively-static assumption."""

import json

import numpy as np
import pytest

from md3d.errors import InputError
from md3d.pipeline.control import (
    carry_object,
    infer_closed,
    lift_trajectory,
    motion_from_trajectory,
    read_trajectory_file,
    stages_from_closed,
)


def test_carry_object_rests_moves_rigidly_and_rests():
    g = np.stack([np.linspace(0, 1, 8), np.zeros(8), np.full(8, 2.0)], axis=1)
    closed = np.array([0, 0, 1, 1, 1, 0, 0, 0], bool)
    centre = np.array([0.3, 0.1, 2.0])
    obj = carry_object(g, closed, centre)
    assert np.allclose(obj[:2], centre)
    offset = centre - g[2]
    assert np.allclose(obj[2:5], g[2:5] + offset, atol=1e-6)
    assert np.allclose(obj[5:], obj[4])
    assert stages_from_closed(closed).tolist() == [0, 0, 1, 1, 1, 2, 2, 2]


def test_infer_closed_between_nearest_approaches():
    g = np.array([[0, 0, 1], [1, 0, 1], [2, 0, 1], [3, 0, 1], [2, 0, 1], [0, 0, 1]], float)
    closed = infer_closed(g, grasp_point=[1, 0.1, 1], place_point=[3, 0, 1.1])
    assert closed.tolist() == [False, True, True, True, False, False]


@pytest.mark.parametrize("suffix", [".npy", ".csv", ".json", ".npz"])
def test_camera_points_used_unchanged(tmp_path, suffix):
    rng = np.random.default_rng(0)
    pts = rng.uniform(0.1, 1.0, (9, 3))
    f = tmp_path / f"traj{suffix}"
    if suffix == ".npy":
        np.save(f, pts)
    elif suffix == ".csv":
        np.savetxt(f, pts, delimiter=",", fmt="%.17g")
    elif suffix == ".json":
        f.write_text(json.dumps({"gripper": pts.tolist()}))
    else:
        np.savez(f, gripper_xyz=pts.astype(np.float32), gripper_closed=np.arange(9) % 2 == 0)
    point_map = np.ones((4, 4, 3))
    m = motion_from_trajectory(f, point_map, object_centre=pts[3], grasp_point=pts[3], place_point=pts[6])
    assert np.array_equal(m.gripper_xyz, pts.astype(np.float32))
    assert m.source == "trajectory"
    if suffix == ".npz":
        assert m.gripper_closed.tolist() == (np.arange(9) % 2 == 0).tolist()
    else:
        assert m.grasp_frame == 3 and m.release_frame == 7


def test_pixels_lifted_through_point_map():
    point_map = np.random.default_rng(1).uniform(0.5, 1.0, (5, 6, 3))
    uv = np.array([[0, 0], [5, 4], [2.4, 3.6]])
    xyz = lift_trajectory(uv, point_map)
    assert np.allclose(xyz, point_map[[0, 4, 4], [0, 5, 2]])


def test_wrong_shapes_and_values(tmp_path):
    pm = np.ones((4, 4, 3))
    with pytest.raises(InputError, match="shape"):
        lift_trajectory(np.zeros((5, 4)), pm)
    with pytest.raises(InputError, match="outside"):
        lift_trajectory(np.array([[0, 0], [9, 0]]), pm)
    pm_hole = pm.copy()
    pm_hole[1, 1] = np.nan
    with pytest.raises(InputError, match="no depth"):
        lift_trajectory(np.array([[0, 0], [1, 1]]), pm_hole)
    bad = tmp_path / "t.txt"
    bad.write_text("not numbers\n")
    with pytest.raises(InputError, match="cannot read"):
        read_trajectory_file(bad)
    with pytest.raises(InputError, match="no such file"):
        read_trajectory_file(tmp_path / "missing.npy")
