"""Tiny hand-built episodes for the evaluation tests: a green "gripper" disc and a red "object" disc."""

from __future__ import annotations

import numpy as np

from md3d.data.episodes.schema import Episode
from md3d.geometry import project

SIZE = 48
GRIPPER_RGB = (40, 200, 60)
OBJECT_RGB = (210, 40, 40)
K = np.array([[50.0, 0.0, 23.5], [0.0, 50.0, 23.5], [0.0, 0.0, 1.0]], dtype=np.float32)


def render(uv_gripper: np.ndarray, uv_object: np.ndarray, size: int = SIZE, seed: int = 0) -> np.ndarray:
    """Frames (T, size, size, 3): textured grey table, red object disc, green gripper disc on top."""
    rng = np.random.default_rng(seed)
    table = (rng.integers(110, 140, (size, size, 1)) * np.ones(3)).astype(np.uint8)
    yy, xx = np.mgrid[0:size, 0:size]
    frames = []
    for g, o in zip(uv_gripper, uv_object, strict=True):
        f = table.copy()
        f[(xx - o[0]) ** 2 + (yy - o[1]) ** 2 <= 4.0**2] = OBJECT_RGB
        f[(xx - g[0]) ** 2 + (yy - g[1]) ** 2 <= 3.0**2] = GRIPPER_RGB
        frames.append(f)
    return np.stack(frames)


def make_episode(key: str = "disc-0", num_frames: int = 8, seed: int = 0) -> Episode:
    """An episode whose gripper moves to the object, carries it, and whose labels project onto the discs."""
    rng = np.random.default_rng(seed)
    z = 1.0
    start, obj0, place = (rng.uniform(10, 38, (3, 2)))
    t = np.linspace(0, 1, num_frames)[:, None]
    half = num_frames // 2
    g_uv = np.where(t < 0.5, start + (obj0 - start) * (t / 0.5), obj0 + (place - obj0) * ((t - 0.5) / 0.5))
    o_uv = np.where(np.arange(num_frames)[:, None] < half, obj0, g_uv)
    to3d = lambda uv: np.c_[(uv[:, 0] - K[0, 2]) * z / K[0, 0], (uv[:, 1] - K[1, 2]) * z / K[1, 1],  # noqa: E731
                            np.full(len(uv), z)]
    gripper, obj = to3d(g_uv), to3d(o_uv)
    assert np.allclose(project(gripper, K)[0], g_uv)
    frames = render(g_uv, o_uv, seed=seed)
    mask = np.zeros((SIZE, SIZE), bool)
    yy, xx = np.mgrid[0:SIZE, 0:SIZE]
    mask[(xx - obj0[0]) ** 2 + (yy - obj0[1]) ** 2 <= 16] = True
    meta = {
        "instruction": "put the red disc somewhere", "object_name": "red disc", "fps": 8.0, "source": "disc",
        "grasp_frame": half, "release_frame": num_frames - 1, "object_radius": 0.08, "gripper_radius": 0.06,
        "image_size": [SIZE, SIZE], "estimators": {"labels": "exact"},
        "gripper_rgb": list(GRIPPER_RGB), "object_rgb": list(OBJECT_RGB),
    }
    closed = np.arange(num_frames) >= half
    return Episode(key=key, frames=frames, gripper=gripper, object=obj, closed=closed, mask=mask, K=K, meta=meta)


def shift_after_first(frames: np.ndarray, k: int) -> np.ndarray:
    """Frames 1.. shifted right by k pixels (edge-filled); frame 0, the conditioning image, unchanged."""
    out = frames.copy()
    out[1:, :, k:] = frames[1:, :, :-k]
    out[1:, :, :k] = frames[1:, :, :1]
    return out
