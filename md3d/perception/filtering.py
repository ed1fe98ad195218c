"""Cleaning a point map before voxelising: flying pixels at depth edges and low-confidence pixels."""

from __future__ import annotations

import numpy as np

from md3d.perception.pointmap import PointMap


def flying_pixels(depth: np.ndarray, valid: np.ndarray, edge_threshold: float = 0.03, radius: int | None = None
                  ) -> np.ndarray:
    """Pixels whose (2 radius + 1)^2 neighbourhood spans a depth range above `edge_threshold` x their depth
    (radius None: 1 px at 640 px width, scaled with the image, so a sensor's edge ramp is caught at any size).

    Depth sensors and resized network outputs both interpolate across object boundaries, leaving points
    floating between foreground and background; those pixels sit on such jumps.
    """
    from md3d.perception.surface import pixel_step

    z = np.asarray(depth, dtype=np.float32)
    r = pixel_step(z.shape[1], 1.0) if radius is None else int(radius)
    zmax, zmin = np.where(valid, z, -np.inf), np.where(valid, z, np.inf)
    for _ in range(r):  # r passes of a 3x3 extremum = a (2r+1)^2 window
        zmax, zmin = _extremum3x3(zmax, np.maximum), _extremum3x3(zmin, np.minimum)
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
