"""Signed distance field of an occupancy grid (voxel units) and its trilinear sampling with gradient.

The Euclidean distance transform is the exact separable lower-envelope algorithm of Felzenszwalb and
Huttenlocher, compiled with numba; it matches `scipy.ndimage.distance_transform_edt` (the tests check
this) and is several times faster single-threaded, which keeps a whole 64^3 plan within tens of ms.
"""

from __future__ import annotations

import numba as nb
import numpy as np

_BIG = 1e20


@nb.njit(cache=True)
def _envelope_1d(f: np.ndarray, d: np.ndarray, v: np.ndarray, z: np.ndarray) -> None:
    """Squared distance transform of one line: d[q] = min_p (q - p)^2 + f[p]; f entries >= _BIG are absent."""
    n = f.shape[0]
    k = -1
    for q in range(n):
        fq = f[q]
        if fq >= _BIG:
            continue
        if k < 0:
            k = 0
            v[0] = q
            z[0] = -_BIG
            z[1] = _BIG
            continue
        while True:
            p = v[k]
            s = ((fq + q * q) - (f[p] + p * p)) / (2.0 * (q - p))  # in float64
            if s <= z[k]:
                k -= 1
            else:
                break
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = _BIG
    if k < 0:
        for q in range(n):
            d[q] = _BIG
        return
    k = 0
    for q in range(n):
        while z[k + 1] < q:
            k += 1
        p = v[k]
        d[q] = (q - p) * (q - p) + f[p]


@nb.njit(cache=True)
def _squared_edt(occupied: np.ndarray, to_free: bool) -> np.ndarray:
    """Squared Euclidean distance (voxels) from every voxel centre to the nearest feature voxel centre.

    Features are the occupied voxels, or the free ones with `to_free` (no inverted copy is made).
    """
    nx, ny, nz = occupied.shape
    # squared distances are integers < 2^24 for any grid up to ~2000 per side: exact in float32
    out = np.empty((nx, ny, nz), dtype=np.float32)
    m = max(nx, ny, nz)
    f = np.empty(m, dtype=np.float32)
    d = np.empty(m, dtype=np.float32)
    v = np.empty(m, dtype=np.int64)
    z = np.empty(m + 1, dtype=np.float64)
    # along z (contiguous): a binary line, two sweeps give the 1D distance directly
    for i in range(nx):
        for j in range(ny):
            last = -1
            for k in range(nz):
                if occupied[i, j, k] != to_free:
                    last = k
                out[i, j, k] = _BIG if last < 0 else (k - last) * (k - last)
            last = -1
            for k in range(nz - 1, -1, -1):
                if occupied[i, j, k] != to_free:
                    last = k
                if last >= 0:
                    dk = (last - k) * (last - k)
                    if dk < out[i, j, k]:
                        out[i, j, k] = dk
    # along y, then x; a line that is all feature (all zero) stays zero and is skipped
    for i in range(nx):
        for k in range(nz):
            nonzero = False
            for j in range(ny):
                f[j] = out[i, j, k]
                nonzero |= f[j] != 0.0
            if nonzero:
                _envelope_1d(f[:ny], d[:ny], v, z)
                for j in range(ny):
                    out[i, j, k] = d[j]
    for j in range(ny):
        for k in range(nz):
            nonzero = False
            for i in range(nx):
                f[i] = out[i, j, k]
                nonzero |= f[i] != 0.0
            if nonzero:
                _envelope_1d(f[:nx], d[:nx], v, z)
                for i in range(nx):
                    out[i, j, k] = d[i]
    return out


@nb.njit(cache=True)
def _signed_edt(occupied: np.ndarray) -> np.ndarray:
    """sqrt(squared EDT to occupied) - sqrt(squared EDT to free), fused to avoid temporaries."""
    out = _squared_edt(occupied, False)
    inside = _squared_edt(occupied, True)
    flat = out.ravel()
    flat_in = inside.ravel()
    for n in range(flat.shape[0]):
        flat[n] = np.sqrt(flat[n]) - np.sqrt(flat_in[n])
    return out


def _as_occupied(occupied) -> np.ndarray:
    arr = getattr(occupied, "occupied", occupied)
    arr = np.asarray(arr)
    if arr.ndim != 3:
        from md3d.errors import InputError

        raise InputError(f"occupied: expected a 3D boolean grid, got shape {arr.shape}")
    return np.ascontiguousarray(arr, dtype=bool)


def distance_to_occupied(occupied) -> np.ndarray:
    """Distance in voxels from each voxel centre to the nearest occupied centre (0 on occupied voxels).

    A grid with nothing occupied gets the grid diagonal everywhere (a finite "far away").
    """
    occ = _as_occupied(occupied)
    cap = float(np.sqrt(np.sum(np.square(occ.shape))))
    if not occ.any():
        return np.full(occ.shape, cap, dtype=np.float32)
    return np.sqrt(_squared_edt(occ, False))


def compute_sdf(occupied) -> np.ndarray:
    """Signed distance (voxels, float32): distance to the nearest occupied voxel centre in free space,
    minus the distance to the nearest free voxel centre inside obstacles (so > 0 free, < 0 occupied).

    Accepts a boolean (X, Y, Z) array or an `OccupancyGrid`.
    """
    occ = _as_occupied(occupied)
    if not occ.any():
        return distance_to_occupied(occ)
    if occ.all():
        return -distance_to_occupied(~occ)
    return _signed_edt(occ)


@nb.njit(cache=True)
def trilinear(sdf: np.ndarray, x: float, y: float, z: float, grad: np.ndarray) -> float:
    """Trilinear value of `sdf` at float voxel coordinates; writes d value / d xyz into `grad`.

    Coordinates are clamped to the grid; along a clamped axis the gradient is zero.
    """
    nx, ny, nz = sdf.shape
    cx = min(max(x, 0.0), nx - 1.0)
    cy = min(max(y, 0.0), ny - 1.0)
    cz = min(max(z, 0.0), nz - 1.0)
    i = min(int(cx), max(nx - 2, 0))
    j = min(int(cy), max(ny - 2, 0))
    k = min(int(cz), max(nz - 2, 0))
    i1 = min(i + 1, nx - 1)
    j1 = min(j + 1, ny - 1)
    k1 = min(k + 1, nz - 1)
    tx = cx - i
    ty = cy - j
    tz = cz - k
    c000 = sdf[i, j, k]
    c001 = sdf[i, j, k1]
    c010 = sdf[i, j1, k]
    c011 = sdf[i, j1, k1]
    c100 = sdf[i1, j, k]
    c101 = sdf[i1, j, k1]
    c110 = sdf[i1, j1, k]
    c111 = sdf[i1, j1, k1]
    c00 = c000 + (c001 - c000) * tz
    c01 = c010 + (c011 - c010) * tz
    c10 = c100 + (c101 - c100) * tz
    c11 = c110 + (c111 - c110) * tz
    c0 = c00 + (c01 - c00) * ty
    c1 = c10 + (c11 - c10) * ty
    value = c0 + (c1 - c0) * tx
    gx = c1 - c0
    d0y = c01 - c00
    d1y = c11 - c10
    gy = d0y + (d1y - d0y) * tx
    e00 = c001 - c000
    e01 = c011 - c010
    e10 = c101 - c100
    e11 = c111 - c110
    e0 = e00 + (e01 - e00) * ty
    e1 = e10 + (e11 - e10) * ty
    gz = e0 + (e1 - e0) * tx
    grad[0] = gx if 0.0 < x < nx - 1.0 else 0.0
    grad[1] = gy if 0.0 < y < ny - 1.0 else 0.0
    grad[2] = gz if 0.0 < z < nz - 1.0 else 0.0
    return value


@nb.njit(cache=True)
def _sample_many(sdf: np.ndarray, pts: np.ndarray, values: np.ndarray, grads: np.ndarray) -> None:
    g = np.empty(3, dtype=np.float64)
    for n in range(pts.shape[0]):
        values[n] = trilinear(sdf, pts[n, 0], pts[n, 1], pts[n, 2], g)
        grads[n, 0] = g[0]
        grads[n, 1] = g[1]
        grads[n, 2] = g[2]


def sample_sdf(sdf: np.ndarray, points_vox: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Trilinear SDF values (...,) and gradients (..., 3) at float voxel coordinates (..., 3)."""
    pts = np.asarray(points_vox, dtype=np.float64)
    flat = np.ascontiguousarray(pts.reshape(-1, 3))
    values = np.empty(len(flat), dtype=np.float64)
    grads = np.empty((len(flat), 3), dtype=np.float64)
    _sample_many(np.ascontiguousarray(sdf, dtype=np.float32), flat, values, grads)
    return values.reshape(pts.shape[:-1]), grads.reshape(pts.shape)
