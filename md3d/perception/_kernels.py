"""Numba kernel for the per-point loop of the occupancy path (voxelising a point map)."""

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
