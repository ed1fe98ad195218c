"""Numba kernels for the per-point loops of perception (voxelising, hidden space, scoring RANSAC planes)."""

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


@numba.njit(cache=True, nogil=True)
def hidden_voxels(
    depth: np.ndarray, K: np.ndarray, origin: np.ndarray, voxel: float, nx: int, ny: int, nz: int, behind: float
) -> np.ndarray:
    """Voxels whose centre is out of view, on a pixel without depth, or more than `behind` past the surface."""
    h, w = depth.shape
    out = np.ones((nx, ny, nz), dtype=np.bool_)
    for k in range(nz):
        z = origin[2] + (k + 0.5) * voxel
        if z <= 1e-9:
            continue
        for i in range(nx):
            u = int(np.rint(K[0, 0] * (origin[0] + (i + 0.5) * voxel) / z + K[0, 2]))
            if u < 0 or u >= w:
                continue
            for j in range(ny):
                v = int(np.rint(K[1, 1] * (origin[1] + (j + 0.5) * voxel) / z + K[1, 2]))
                if v < 0 or v >= h:
                    continue
                d = depth[v, u]
                out[i, j, k] = d <= 0 or z > d + behind
    return out


@numba.njit(cache=True, nogil=True)
def extrude_rays(surface: np.ndarray, origin: np.ndarray, voxel: float, steps: int) -> np.ndarray:
    """`surface` plus, for every surface voxel, the voxels hit by `steps` half-voxel steps away from the camera."""
    nx, ny, nz = surface.shape
    out = surface.copy()
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if not surface[i, j, k]:
                    continue
                x = origin[0] + (i + 0.5) * voxel
                y = origin[1] + (j + 0.5) * voxel
                z = origin[2] + (k + 0.5) * voxel
                norm = np.sqrt(x * x + y * y + z * z)
                if norm < 1e-12:
                    continue
                dx, dy, dz = x / norm, y / norm, z / norm
                for t in range(1, steps + 1):
                    s = 0.5 * t * voxel
                    fi = (x + dx * s - origin[0]) / voxel
                    fj = (y + dy * s - origin[1]) / voxel
                    fk = (z + dz * s - origin[2]) / voxel
                    if fi >= 0 and fj >= 0 and fk >= 0 and fi < nx and fj < ny and fk < nz:
                        out[int(fi), int(fj), int(fk)] = True
    return out
