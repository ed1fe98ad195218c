"""Shared foundation: atomic outputs, camera geometry, video/image I/O, the episode schema, CLI errors."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from md3d.data.episodes.schema import REQUIRED_META, Episode, make_key
from md3d.errors import DataError, InputError
from md3d.geometry import (
    as_intrinsics,
    crop_intrinsics,
    project,
    scale_intrinsics,
    unproject,
    unproject_pixel,
)
from md3d.io import read_image, read_video, write_image, write_video
from md3d.io.video import decode_video, encode_video
from md3d.utils.atomic import atomic_dir, atomic_path

K = np.array([[100.0, 0, 31.5], [0, 110.0, 23.5], [0, 0, 1]])


def test_atomic_path_leaves_nothing_on_error(tmp_path):
    target = tmp_path / "out.txt"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("boom")
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []


def test_atomic_dir_replaces_on_success(tmp_path):
    final = tmp_path / "run"
    with atomic_dir(final) as tmp:
        (tmp / "a.txt").write_text("1")
        assert not final.exists()
    assert (final / "a.txt").read_text() == "1"
    with atomic_dir(final) as tmp:
        (tmp / "b.txt").write_text("2")
    assert sorted(p.name for p in final.iterdir()) == [".md3d-output.json", "b.txt"]  # + the md3d marker
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


def test_project_unproject_round_trip():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 2.0, size=(48, 64))
    pts = unproject(depth, K)
    uv, z = project(pts, K)
    u, v = np.meshgrid(np.arange(64), np.arange(48))
    np.testing.assert_allclose(uv[..., 0], u, atol=1e-9)
    np.testing.assert_allclose(uv[..., 1], v, atol=1e-9)
    np.testing.assert_allclose(z, depth)
    np.testing.assert_allclose(unproject_pixel(uv[5, 7], depth[5, 7], K), pts[5, 7])


def test_intrinsics_parsing_and_resizing():
    np.testing.assert_allclose(as_intrinsics([100, 110, 31.5, 23.5]), K)
    with pytest.raises(InputError, match="intrinsics"):
        as_intrinsics([1, 2, 3])
    with pytest.raises(InputError, match="positive"):
        as_intrinsics([-1, 1, 0, 0])
    # A point projects to the same relative place after resizing by 2 (pixel-centre convention).
    p = np.array([0.1, -0.05, 1.0])
    uv, _ = project(p, K)
    uv2, _ = project(p, scale_intrinsics(K, 2.0, 2.0))
    np.testing.assert_allclose(uv2, (uv + 0.5) * 2 - 0.5)
    uv3, _ = project(p, crop_intrinsics(K, 4, 3))
    np.testing.assert_allclose(uv3, uv - [4, 3])


@pytest.mark.parametrize("size", [(16, 16), (33, 47), (64, 96)])
def test_video_round_trip(tmp_path, size):
    rng = np.random.default_rng(1)
    h, w = size
    # Smooth content so lossy H.264 stays close.
    base = np.linspace(0, 255, w, dtype=np.float64)[None, :, None].repeat(h, 0).repeat(3, 2)
    frames = np.stack([np.clip(base + 10 * t, 0, 255) for t in range(5)]).astype(np.uint8)
    frames[..., 1] = rng.integers(100, 110, size=frames.shape[:3])
    path = write_video(tmp_path / "v.mp4", frames, fps=5)
    back = read_video(path)
    assert back.shape == frames.shape
    assert np.abs(back.astype(int) - frames.astype(int)).mean() < 6


def test_video_rejects_corrupt_bytes():
    frames = np.zeros((3, 16, 16, 3), np.uint8)
    data = encode_video(frames)
    with pytest.raises(DataError):
        decode_video(data[: len(data) // 3])
    with pytest.raises(InputError):
        encode_video(np.zeros((3, 16, 16), np.uint8))


def test_image_round_trip_and_errors(tmp_path):
    img = np.random.default_rng(2).integers(0, 255, (20, 30, 3), dtype=np.uint8)
    write_image(tmp_path / "a.png", img)
    np.testing.assert_array_equal(read_image(tmp_path / "a.png"), img)
    (tmp_path / "bad.png").write_bytes(b"not an image")
    with pytest.raises(InputError, match="cannot read"):
        read_image(tmp_path / "bad.png")
    with pytest.raises(InputError, match="no such file"):
        read_image(tmp_path / "missing.png")


def _episode(**over):
    t, h, w = 4, 8, 10
    kw = dict(
        key=make_key("synthetic", "0001"),
        frames=np.zeros((t, h, w, 3), np.uint8),
        gripper=np.zeros((t, 3)),
        object=np.zeros((t, 3)),
        closed=np.zeros(t, bool),
        mask=np.zeros((h, w), bool),
        K=K,
        meta={k: 0 for k in REQUIRED_META},
    )
    kw.update(over)
    return Episode(**kw)


def test_episode_schema_checks():
    ep = _episode()
    assert ep.num_frames == 4 and ep.gripper.dtype == np.float32
    assert make_key("bridge.v2", "a/b c") == "bridge_v2-a_b_c"
    with pytest.raises(DataError, match="gripper"):
        _episode(gripper=np.zeros((3, 3)))
    with pytest.raises(DataError, match="key"):
        _episode(key="a.b")
    with pytest.raises(DataError, match="meta.json lacks"):
        _episode(meta={"instruction": "x"})
    with pytest.raises(DataError, match="non-finite"):
        _episode(object=np.full((4, 3), np.nan))


def test_cli_errors_are_one_line(tmp_path):
    script = tmp_path / "cli.py"
    script.write_text(
        "from md3d.utils.cli import reports_errors\n"
        "from md3d.errors import InputError\n"
        "@reports_errors\n"
        "def main():\n"
        "    raise InputError('image: no such file x.png')\n"
        "main()\n"
    )
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True)
    assert res.returncode == 2
    assert res.stderr.strip() == "error: image: no such file x.png"


def test_atomic_outputs_get_umask_permissions(tmp_path):
    import os

    old = os.umask(0o022)
    try:
        with atomic_path(tmp_path / "f.txt") as tmp:
            tmp.write_text("x")
        with atomic_dir(tmp_path / "d"):
            pass
    finally:
        os.umask(old)
    assert (tmp_path / "f.txt").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "d").stat().st_mode & 0o777 == 0o755


REPO = __import__("pathlib").Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["sample.py", "nosuchkey=1"], "error: config: Could not override 'nosuchkey'."),
        (["curate.py", "source=nosuch"], "error: config: In 'curate': Could not find 'source/nosuch'"),
    ],
)
def test_config_typos_are_one_line_and_exit_2(argv, expected):
    res = subprocess.run([sys.executable, *argv], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(expected), res.stderr
    assert "synthetic" in lines[0] or "nosuchkey" in lines[0]


def test_one_line_config_error_lists_options_inline():
    from md3d.utils.cli import one_line_config_error

    msg = "In 'train': Could not find 'trainer/x'\n\nAvailable options in 'trainer':\n\tcpu\n\tgpu\nConfig search path:\n\tprovider=main"
    assert one_line_config_error(msg) == "In 'train': Could not find 'trainer/x' Available options in 'trainer': cpu, gpu"
