"""`python -m md3d.perception`: outputs in out_dir on success; one line and exit 2 on bad input."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from md3d.io import write_image

ROOT = Path(__file__).resolve().parents[2]


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "md3d.perception", *args], cwd=ROOT, capture_output=True, text=True, timeout=300
    )


@pytest.fixture(scope="module")
def files(tmp_path_factory, box_scene):
    d = tmp_path_factory.mktemp("cli")
    write_image(d / "rgb.png", box_scene.image)
    np.save(d / "depth.npy", box_scene.depth)
    np.save(d / "K.npy", box_scene.K)
    return d


@pytest.mark.slow
def test_cli_writes_every_output(files, box_scene):
    (u, v), (tu, tv) = box_scene.object_px, box_scene.target_px
    out = files / "out"
    r = _cli(f"image={files / 'rgb.png'}", "scene=depth", f"scene.depth={files / 'depth.npy'}",
             f"scene.intrinsics={files / 'K.npy'}", f"object=[{u},{v}]", f"target=[{tu},{tv}]",
             "gripper_xyz=[0.1,-0.3,0.9]", "grid.shape=[32,32,32]", f"out_dir={out}")
    assert r.returncode == 0, r.stderr
    names = {p.name for p in out.iterdir() if p.name != ".md3d-output.json"}  # the md3d output marker
    assert names == {"occupancy.npz", "scene.ply", "mask.png", "scene.json", "overlay.png", "occupancy.png"}
    meta = json.loads((out / "scene.json").read_text())
    assert meta["grid_shape"] == [32, 32, 32] and meta["gripper_start"] == [0.1, -0.3, 0.9]
    assert not any(p.name.startswith(".") for p in files.iterdir())  # no temp folder left behind


def test_cli_takes_object_points_and_a_box(files, box_scene):
    (u, v), (tu, tv) = box_scene.object_px, box_scene.target_px
    out = files / "prompted"
    r = _cli(f"image={files / 'rgb.png'}", "scene=depth", f"scene.depth={files / 'depth.npy'}",
             f"scene.intrinsics={files / 'K.npy'}", f"object=[{u},{v}]", f"target=[{tu},{tv}]",
             f"object_points=[[{u},{v - 2},1],[{tu},{tv},0]]", f"box=[{u - 30},{v - 30},{u + 30},{v + 30}]",
             "gripper_xyz=[0.1,-0.3,0.9]", "grid.shape=[32,32,32]", f"out_dir={out}")
    assert r.returncode == 0, r.stderr
    meta = json.loads((out / "scene.json").read_text())
    assert meta["clicks"]["object_points"] == [[u, v - 2, 1], [tu, tv, 0]]
    assert meta["clicks"]["box"] == [u - 30, v - 30, u + 30, v + 30]


@pytest.mark.parametrize(
    "extra, match",
    [
        (["scene.depth={d}/depth.npy", "scene.intrinsics={d}/K.npy", "object=[900,10]"],
         "object: click (900, 10) is outside the 160x120 image"),
        (["scene=vggt", "scene.checkpoint=/nonexistent/vggt"], "pip install git+https://github.com/facebookresearch/vggt"),
        (["scene.depth={d}/depth.npy", "scene.intrinsics={d}/K.npy", "object_points=[[1,2,5]]"],
         "object_points: the third value is 1 (on the object) or 0 (not on it)"),
    ],
)
@pytest.mark.slow
def test_cli_bad_input_is_one_line_and_exit_2(files, box_scene, extra, match):
    (u, v), (tu, tv) = box_scene.object_px, box_scene.target_px
    base = [f"image={files / 'rgb.png'}", f"object=[{u},{v}]", f"target=[{tu},{tv}]", "gripper_xyz=[0,0,1]",
            f"out_dir={files / 'bad'}"]
    r = _cli(*base, *(e.format(d=files) for e in extra))  # later overrides win
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and match in lines[0], r.stderr
    assert not (files / "bad").exists()
