"""Pinhole camera geometry in the OpenCV frame (x right, y down, z forward), shared by every part."""

from __future__ import annotations

import numpy as np

from md3d.errors import InputError


def as_intrinsics(K: object) -> np.ndarray:
    """Return a validated 3x3 float64 intrinsics matrix from a 3x3 array or [fx, fy, cx, cy]."""
    arr = np.asarray(K, dtype=np.float64)
    if arr.shape == (4,):
        fx, fy, cx, cy = arr
        arr = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    if arr.shape != (3, 3):
        raise InputError(f"intrinsics: expected a 3x3 matrix or [fx, fy, cx, cy], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or arr[0, 0] <= 0 or arr[1, 1] <= 0:
        raise InputError("intrinsics: fx and fy must be positive and all entries finite")
    return arr


def project(points: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project camera-frame points (..., 3) to pixels (..., 2); also return depth z (...)."""
    p = np.asarray(points, dtype=np.float64)
    K = as_intrinsics(K)
    z = p[..., 2]
    safe_z = np.where(np.abs(z) < 1e-9, 1e-9, z)
    u = K[0, 0] * p[..., 0] / safe_z + K[0, 2]
    v = K[1, 1] * p[..., 1] / safe_z + K[1, 2]
    return np.stack([u, v], axis=-1), z


def unproject(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Lift a depth map (H, W) to camera-frame points (H, W, 3); pixel centres at integer coordinates."""
    K = as_intrinsics(K)
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    z = depth.astype(np.float64)
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], axis=-1)


def unproject_pixel(uv: np.ndarray, depth: float | np.ndarray, K: np.ndarray) -> np.ndarray:
    """Lift pixel coordinates (..., 2) with depth (...) to camera-frame points (..., 3)."""
    K = as_intrinsics(K)
    uv = np.asarray(uv, dtype=np.float64)
    z = np.asarray(depth, dtype=np.float64)
    x = (uv[..., 0] - K[0, 2]) * z / K[0, 0]
    y = (uv[..., 1] - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, np.broadcast_to(z, x.shape)], axis=-1)


def scale_intrinsics(K: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """Intrinsics after resizing an image by factors (sx, sy) (pixel-centre convention)."""
    K = as_intrinsics(K).copy()
    K[0, 0] *= sx
    K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
    K[1, 1] *= sy
    K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    return K


def crop_intrinsics(K: np.ndarray, x0: float, y0: float) -> np.ndarray:
    """Intrinsics after cropping an image so that pixel (x0, y0) becomes the new origin."""
    K = as_intrinsics(K).copy()
    K[0, 2] -= x0
    K[1, 2] -= y0
    return K
