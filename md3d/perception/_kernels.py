"""Numba kernels for the per-point loops of perception (voxelising a point map, scoring RANSAC planes)."""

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
def count_inliers(points: np.ndarray, normals: np.ndarray, offsets: np.ndarray, distance: float) -> np.ndarray:
    """Number of points (N, 3) within `distance` of each plane (normals (M, 3), offsets (M,))."""
    counts = np.zeros(normals.shape[0], dtype=np.int64)
    for m in range(normals.shape[0]):
        nx, ny, nz, d = normals[m, 0], normals[m, 1], normals[m, 2], offsets[m]
        c = 0
        for n in range(points.shape[0]):
            if abs(points[n, 0] * nx + points[n, 1] * ny + points[n, 2] * nz + d) < distance:
                c += 1
        counts[m] = c
    return counts
