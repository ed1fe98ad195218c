"""Cleaning a point map before voxelising: flying pixels at depth edges and low-confidence pixels."""

from __future__ import annotations

import numpy as np

from md3d.perception.pointmap import PointMap


def flying_pixels(depth: np.ndarray, valid: np.ndarray, edge_threshold: float = 0.03) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood spans a depth range above `edge_threshold` x their depth.

    Depth sensors and resized network outputs both interpolate across object boundaries, leaving points
    floating between foreground and background; those pixels sit on such jumps.
    """
    z = np.asarray(depth, dtype=np.float32)
    zmax = _extremum3x3(np.where(valid, z, -np.inf), np.maximum)
    zmin = _extremum3x3(np.where(valid, z, np.inf), np.minimum)
    return valid & ((zmax - zmin) > edge_threshold * z)


def _extremum3x3(a: np.ndarray, op: np.ufunc) -> np.ndarray:
    """Separable 3x3 max/min filter (borders use the pixels that exist), much faster than scipy.ndimage here."""
    for axis in (0, 1):
        out = a.copy()
        lead = [slice(None)] * 2
        lag = [slice(None)] * 2
        lead[axis], lag[axis] = slice(1, None), slice(None, -1)
        op(out[tuple(lead)], a[tuple(lag)], out=out[tuple(lead)])
        op(out[tuple(lag)], a[tuple(lead)], out=out[tuple(lag)])
        a = out
    return a


def filter_pointmap(pm: PointMap, edge_threshold: float | None = 0.03, min_confidence: float = 0.0) -> np.ndarray:
    """Valid-pixel mask (H, W) after dropping flying pixels (`edge_threshold` None = keep) and low confidence."""
    valid = pm.valid & (pm.confidence >= min_confidence) if min_confidence > 0 else pm.valid
    if edge_threshold is not None and edge_threshold > 0:
        valid = valid & ~flying_pixels(pm.points[..., 2], valid, edge_threshold)
    return valid
