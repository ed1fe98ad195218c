"""Numba kernels for the per-point loops of the occupancy path (voxelising, depth-edge test)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def voxelise_flat(
    points: np.ndarray, mask: np.ndarray, origin: np.ndarray, inv_voxel: float, nx: int, ny: int, nz: int
) -> np.ndarray:
    """Bool grid (nx, ny, nz) marking voxels that hold a point of `points` (N, 3) where `mask` (N,) is set."""
    grid = np.zeros((nx, ny, nz), dtype=np.bool_)
    for n in range(points.shape[0]):
        if not mask[n]:
            continue
        fi = (points[n, 0] - origin[0]) * inv_voxel
        fj = (points[n, 1] - origin[1]) * inv_voxel
        fk = (points[n, 2] - origin[2]) * inv_voxel
        if fi >= 0 and fj >= 0 and fk >= 0 and fi < nx and fj < ny and fk < nz:
            grid[int(fi), int(fj), int(fk)] = True
    return grid


@numba.njit(cache=True, nogil=True)
def depth_edges(z: np.ndarray, valid: np.ndarray, threshold: float) -> np.ndarray:
    """Valid pixels whose valid 3x3 neighbourhood spans a depth range above `threshold` x their own depth."""
    h, w = z.shape
    out = np.zeros((h, w), dtype=np.bool_)
    for r in range(h):
        for c in range(w):
            if not valid[r, c]:
                continue
            lo = z[r, c]
            hi = lo
            for dr in range(-1, 2):
                rr = r + dr
                if rr < 0 or rr >= h:
                    continue
                for dc in range(-1, 2):
                    cc = c + dc
                    if cc < 0 or cc >= w or not valid[rr, cc]:
                        continue
                    v = z[rr, cc]
                    if v < lo:
                        lo = v
                    elif v > hi:
                        hi = v
            out[r, c] = hi - lo > threshold * z[r, c]
    return out
