"""Depth and intrinsics loading: the formats a lab's RGB-D camera produces, and clear errors otherwise."""

import json

import numpy as np
import pytest

from md3d.errors import InputError
from md3d.perception.camera import load_depth, load_intrinsics

from .conftest import DATA, TUM

K4 = [525.0, 525.0, 319.5, 239.5]


def test_intrinsics_from_list_matrix_npy_and_simple_json(tmp_path):
    expected = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])
    np.testing.assert_allclose(load_intrinsics(K4), expected)
    np.save(tmp_path / "K.npy", expected)
    np.testing.assert_allclose(load_intrinsics(tmp_path / "K.npy"), expected)
    (tmp_path / "k.json").write_text(json.dumps(dict(zip(("fx", "fy", "cx", "cy"), K4, strict=True))))
    np.testing.assert_allclose(load_intrinsics(str(tmp_path / "k.json")), expected)


def test_intrinsics_from_open3d_camera_json():
    path = DATA / "rgbd" / "camera_primesense.json"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    K = load_intrinsics(path, image_size=(480, 640))  # column-major intrinsic_matrix
    np.testing.assert_allclose(K, [[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])
    with pytest.raises(InputError, match="640x480"):
        load_intrinsics(path, image_size=(240, 320))


@pytest.mark.parametrize(
    "spec, match",
    [([525.0, 525.0, 319.5], "3x3"), ([-1.0, 525.0, 319.5, 239.5], "positive"), (["a", 1, 2, 3], "numbers"),
     ("missing.json", "no such file")],
)
def test_malformed_intrinsics(spec, match):
    with pytest.raises(InputError, match=match):
        load_intrinsics(spec)


def test_bad_json_intrinsics(tmp_path):
    (tmp_path / "bad.json").write_text("{fx: 1")
    with pytest.raises(InputError, match="not valid JSON"):
        load_intrinsics(tmp_path / "bad.json")
    (tmp_path / "other.json").write_text('{"focal": 3}')
    with pytest.raises(InputError, match="intrinsic_matrix"):
        load_intrinsics(tmp_path / "other.json")


def test_depth_png_scale_and_npy(tmp_path):
    if not (TUM / "TUM_depth.png").is_file():
        pytest.skip("TUM frame not found")
    depth = load_depth(TUM / "TUM_depth.png", depth_scale=5000)
    assert depth.shape == (480, 640) and depth.dtype == np.float32
    good = depth[depth > 0]
    assert 1.5 < np.median(good) < 3.5  # an office desk seen from ~2 m
    np.save(tmp_path / "d.npy", depth)
    np.testing.assert_array_equal(load_depth(tmp_path / "d.npy"), depth)


def test_depth_all_zero_or_nan_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="every pixel"):
        load_depth(np.zeros((4, 5)))
    np.save(tmp_path / "nan.npy", np.full((4, 5), np.nan))
    with pytest.raises(InputError, match="every pixel"):
        load_depth(tmp_path / "nan.npy")
    with pytest.raises(InputError, match="depth_scale"):
        from PIL import Image

        Image.fromarray(np.ones((4, 5), np.uint16) * 1000).save(tmp_path / "d.png")
        load_depth(tmp_path / "d.png", depth_scale=0)
