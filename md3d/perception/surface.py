"""Per-pixel surface analysis of an organised point map (normals), with a small content-keyed cache so a
second click on the same frame reuses the work done for the first."""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

import numpy as np

_CACHE: OrderedDict[Hashable, Any] = OrderedDict()
CACHE_SIZE = 8
NORMAL_STEP = 2.0  # px at 640 px width between the points a normal is taken from
NORMAL_SMOOTH = 1.0  # px at 640 px width of the edge-aware smoothing before


def array_key(*arrays: np.ndarray) -> str:
    """Content digest of arrays (dtype, shape and bytes): equal for equal data, whatever object holds it."""
    from md3d.perception._kernels import content_hash

    parts = []
    for a in arrays:
        a = np.ascontiguousarray(a)
        raw = a.reshape(-1).view(np.uint8)
        pad = (-len(raw)) % 4
        if pad:
            raw = np.concatenate([raw, np.zeros(pad, np.uint8)])
        parts.append(f"{a.dtype.str}{a.shape}:{int(content_hash(raw.view(np.uint32))):016x}")
    return hashlib.blake2b("|".join(parts).encode(), digest_size=16).hexdigest()


def cached(key: Hashable, compute: Callable[[], Any]) -> Any:
    """The value stored under `key`, computed (and kept among the last CACHE_SIZE) on a miss."""
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    value = compute()
    _CACHE[key] = value
    while len(_CACHE) > CACHE_SIZE:
        _CACHE.popitem(last=False)
    return value


def clear_cache() -> None:
    """Forget every cached result."""
    _CACHE.clear()


def pixel_step(width: int, step: float) -> int:
    """A length of `step` pixels at 640 px image width, scaled to an image `width` px wide (at least 1)."""
    return max(1, int(round(step * width / 640.0)))


def surface_normals(points: np.ndarray, valid: np.ndarray, step: int, smooth: int, max_jump: float = 0.02,
                    key: str | None = None) -> np.ndarray:
    """Unit normals (H, W, 3) float32 towards the camera (zero where unknown) of the point map smoothed over
    `smooth` px (edge-aware, against sensor noise), from points `step` px apart; cached under the content
    `key` of (points, valid) when given."""
    from md3d.perception._kernels import organised_normals, smooth_points

    def compute() -> np.ndarray:
        pts = np.ascontiguousarray(points, dtype=np.float32)
        ok = np.ascontiguousarray(valid)
        if smooth > 0:
            pts = smooth_points(pts, ok, int(smooth), float(max_jump))
        return organised_normals(pts, ok, int(step), float(max_jump))

    if key is None:
        return compute()
    return cached(("normals", key, int(step), int(smooth), float(max_jump)), compute)


def sampled_normals(points: np.ndarray, valid: np.ndarray, pixels: np.ndarray, step: int, smooth: int,
                    max_jump: float = 0.02) -> np.ndarray:
    """surface_normals at the flat pixel indices `pixels` only (N, 3): the same values, each computed from
    the points around it (a plane search that looks at a sample of pixels needs no whole map)."""
    from md3d.perception._kernels import normals_at

    return normals_at(np.ascontiguousarray(points, dtype=np.float32), np.ascontiguousarray(valid),
                      np.asarray(pixels, dtype=np.int64), int(step), int(smooth), float(max_jump))
