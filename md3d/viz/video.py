"""Validation videos: ground truth | generated, side by side, with the projected 3D trajectory drawn on both."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from md3d.errors import InputError
from md3d.geometry import project
from md3d.io import write_video
from md3d.viz.overlay import GRIPPER_COLOR, OBJECT_COLOR, draw_tracks


def side_by_side(gt: np.ndarray, generated: np.ndarray, K: np.ndarray, gripper_xyz: np.ndarray,
                 object_xyz: np.ndarray, closed: np.ndarray | None = None, gap: int = 2) -> np.ndarray:
    """Frames (T, H, 2W + gap, 3): GT left, generated right, gripper and object tracks projected with K."""
    gt, gen = np.asarray(gt, np.uint8), np.asarray(generated, np.uint8)
    if gt.shape != gen.shape or gt.ndim != 4:
        raise InputError(f"side_by_side: GT {gt.shape} and generated {gen.shape} must be equal (T, H, W, 3)")
    uv_g, _ = project(np.asarray(gripper_xyz), K)
    uv_o, _ = project(np.asarray(object_xyz), K)
    fill = [np.ones(len(uv_o), bool), np.asarray(closed, bool) if closed is not None else True]
    panels = [draw_tracks(v, [uv_o, uv_g], [OBJECT_COLOR, GRIPPER_COLOR], filled=fill) for v in (gt, gen)]
    sep = np.full((*gt.shape[:2], gap, 3), 255, np.uint8)
    return np.concatenate([panels[0], sep, panels[1]], axis=2)


def side_by_side_video(gt: np.ndarray, generated: np.ndarray, K: np.ndarray, gripper_xyz: np.ndarray,
                       object_xyz: np.ndarray, path: str | Path, fps: float = 5.0,
                       closed: np.ndarray | None = None) -> Path:
    """Write `side_by_side(...)` as an mp4 at `path` (atomically) and return the path."""
    return write_video(path, side_by_side(gt, generated, K, gripper_xyz, object_xyz, closed), fps=fps)
