"""Shared fixtures for perception tests: a ray-cast box-on-table scene with known geometry, the real TUM frame."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / ".." / "shared" / "data"
TUM = DATA / "rgbd" / "tum"
DIE_BOX_TUM = (124, 197, 171, 243)  # the yellow foam die in TUM_color.png (u0, v0, u1, v1), hand-checked


@dataclass
class BoxScene:
    image: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    up: np.ndarray  # table normal, towards the camera
    offset: float  # up . p + offset = 0 on the table
    box_centre: np.ndarray
    box_sides: np.ndarray  # across, along, height
    object_px: tuple[int, int]
    target_px: tuple[int, int]
    target_xyz: np.ndarray


def render_box_on_table(
    w: int = 160,
    h: int = 120,
    sides: tuple[float, float, float] = (0.2, 0.2, 0.3),
    tilt_deg: float = 35.0,
    K: np.ndarray | None = None,
    distance: float = 1.3,
) -> BoxScene:
    """Ray-cast a table plane 0.8 m below a camera pitched down by `tilt_deg` with a box standing on it,
    `distance` metres ahead of the point below the camera."""
    K = np.array([[140.0, 0, (w - 1) / 2], [0, 140.0, (h - 1) / 2], [0, 0, 1]]) if K is None else np.asarray(K)
    a = np.deg2rad(tilt_deg)
    up = np.array([0.0, -np.cos(a), -np.sin(a)])  # camera pitched down: world up leans towards -z
    fwd = np.array([0.0, 0.0, 1.0]) - up[2] * up  # the optical axis, made horizontal
    fwd = fwd / np.linalg.norm(fwd)
    across = np.cross(up, fwd)
    height = 0.8
    offset = height  # camera 0.8 m above the table: up . 0 + offset = 0.8 > 0
    foot = -height * up  # point of the table below the camera
    sides_arr = np.asarray(sides, dtype=np.float64)
    centre = foot + distance * fwd + sides_arr[2] / 2 * up
    R = np.stack([across, fwd, up])  # rows: box axes in camera coordinates

    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    nd = rays @ up
    t_plane = np.where(nd < -1e-9, -offset / np.where(nd < -1e-9, nd, -1.0), np.inf)
    o = R @ (-centre)  # ray origin (camera) in box coordinates
    d = rays @ R.T
    half = sides_arr / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - o) / d
        t2 = (half - o) / d
    tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
    hit_box = (tmax >= tmin) & (tmin > 0)
    t = np.where(hit_box & (tmin < t_plane), tmin, t_plane)
    depth = np.where(np.isfinite(t) & (t < 10), t, 0.0).astype(np.float32)  # rays[..., 2] == 1
    box_px = hit_box & (tmin < t_plane)
    image = np.full((h, w, 3), 170, dtype=np.uint8)
    image[box_px] = (200, 40, 40)
    image[depth == 0] = (60, 60, 60)
    vv, uu = np.nonzero(box_px)
    object_px = (int(np.median(uu)), int(np.median(vv)))
    target_px = (int(0.8 * w), int(np.median(vv)) + 5)
    target_xyz = rays[target_px[1], target_px[0]] * depth[target_px[1], target_px[0]]
    return BoxScene(image, depth, K, up, offset, centre, sides_arr, object_px, target_px, target_xyz)


@pytest.fixture(scope="session")
def box_scene() -> BoxScene:
    return render_box_on_table()


@pytest.fixture(scope="session")
def tum() -> dict:
    if not (TUM / "TUM_color.png").is_file():
        pytest.skip(f"real TUM RGB-D frame not found under {TUM}")
    from md3d.io import read_image

    return {
        "image": read_image(TUM / "TUM_color.png"),
        "depth": TUM / "TUM_depth.png",
        "scale": 5000.0,
        "K": [525.0, 525.0, 319.5, 239.5],
    }


@pytest.fixture(scope="session")
def icl() -> dict:
    """The first frame of the ICL-like living-room sequence: its image and a `scene=depth` config (mm depth,
    Open3D camera JSON)."""
    root = DATA / "rgbd"
    if not (root / "icl_like_seq" / "depth" / "00000.png").is_file():
        pytest.skip(f"ICL-like sequence not found under {root}")
    from md3d.io import read_image

    return {
        "image": read_image(root / "icl_like_seq" / "color" / "00000.jpg"),
        "cfg": depth_cfg(root / "icl_like_seq" / "depth" / "00000.png", root / "camera_primesense.json", 1000.0),
    }


def depth_cfg(depth, K, scale: float = 1.0) -> dict:
    """A `scene=depth` config for arrays or files."""
    return {"_target_": "md3d.perception.sources.DepthSource", "depth": depth, "intrinsics": K, "depth_scale": scale}
