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


@numba.njit(cache=True, nogil=True)
def _normal_at(points: np.ndarray, valid: np.ndarray, v: int, u: int, step: int,
               max_jump: float) -> tuple[bool, np.float32, np.float32, np.float32]:
    """organised_normals at the valid pixel (v, u): whether it has one, and the normal."""
    h, w = valid.shape
    zero = np.float32(0.0)
    z = points[v, u, 2]
    lim = max_jump * z * step
    ua, ub, va, vb = u, u, v, v
    if u - step >= 0 and valid[v, u - step] and abs(points[v, u - step, 2] - z) <= lim:
        ua = u - step
    if u + step < w and valid[v, u + step] and abs(points[v, u + step, 2] - z) <= lim:
        ub = u + step
    if v - step >= 0 and valid[v - step, u] and abs(points[v - step, u, 2] - z) <= lim:
        va = v - step
    if v + step < h and valid[v + step, u] and abs(points[v + step, u, 2] - z) <= lim:
        vb = v + step
    if ua == ub or va == vb:
        return False, zero, zero, zero
    ax = points[v, ub, 0] - points[v, ua, 0]
    ay = points[v, ub, 1] - points[v, ua, 1]
    az = points[v, ub, 2] - points[v, ua, 2]
    bx = points[vb, u, 0] - points[va, u, 0]
    by = points[vb, u, 1] - points[va, u, 1]
    bz = points[vb, u, 2] - points[va, u, 2]
    nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    norm = np.sqrt(nx * nx + ny * ny + nz * nz)
    if norm < 1e-12:
        return False, zero, zero, zero
    if nx * points[v, u, 0] + ny * points[v, u, 1] + nz * z > 0:  # face the camera
        norm = -norm
    return True, nx / norm, ny / norm, nz / norm


@numba.njit(cache=True, nogil=True)
def organised_normals(points: np.ndarray, valid: np.ndarray, step: int, max_jump: float) -> np.ndarray:
    """Unit normals (H, W, 3) of an organised point map from central differences `step` px apart, turned
    towards the camera; one-sided where a neighbour is missing or across a relative depth jump above
    `max_jump` per pixel; zero where no tangent pair exists."""
    h, w = valid.shape
    out = np.zeros((h, w, 3), dtype=np.float32)
    for v in range(h):
        for u in range(w):
            if valid[v, u]:
                ok, nx, ny, nz = _normal_at(points, valid, v, u, step, max_jump)
                if ok:
                    out[v, u, 0], out[v, u, 1], out[v, u, 2] = nx, ny, nz
    return out


@numba.njit(cache=True, nogil=True)
def _row_mean(points: np.ndarray, valid: np.ndarray, v: int, u: int, radius: int, max_jump: float,
              out: np.ndarray) -> None:
    """smooth_points' row pass at pixel (v, u), into `out` (3,)."""
    w = valid.shape[1]
    if not valid[v, u]:
        out[0], out[1], out[2] = points[v, u, 0], points[v, u, 1], points[v, u, 2]
        return
    z = points[v, u, 2]
    sx, sy, sz, n = 0.0, 0.0, 0.0, 0
    for k in range(max(0, u - radius), min(w, u + radius + 1)):
        if valid[v, k] and abs(points[v, k, 2] - z) <= max_jump * z * (abs(k - u) + 1):
            sx += points[v, k, 0]
            sy += points[v, k, 1]
            sz += points[v, k, 2]
            n += 1
    out[0], out[1], out[2] = sx / n, sy / n, sz / n


@numba.njit(cache=True, nogil=True)
def _smoothed_at(points: np.ndarray, valid: np.ndarray, v: int, u: int, radius: int, max_jump: float,
                 out: np.ndarray, rows: np.ndarray) -> None:
    """smooth_points at pixel (v, u) (its column pass over the row pass around it), into `out` (3,);
    `rows` (2 radius + 1, 3): room for the row pass."""
    h = valid.shape[0]
    _row_mean(points, valid, v, u, radius, max_jump, out)
    if not valid[v, u]:
        return
    z = out[2]
    sx, sy, sz, n = 0.0, 0.0, 0.0, 0
    for k in range(max(0, v - radius), min(h, v + radius + 1)):
        row = rows[k - v + radius]
        _row_mean(points, valid, k, u, radius, max_jump, row)
        if valid[k, u] and abs(row[2] - z) <= max_jump * z * (abs(k - v) + 1):
            sx += row[0]
            sy += row[1]
            sz += row[2]
            n += 1
    out[0], out[1], out[2] = sx / n, sy / n, sz / n


@numba.njit(cache=True, nogil=True)
def normals_at(points: np.ndarray, valid: np.ndarray, pixels: np.ndarray, step: int, smooth: int,
               max_jump: float) -> np.ndarray:
    """organised_normals of smooth_points (`smooth` px; 0 = none) at the flat pixel indices `pixels` only,
    (N, 3): each from the smoothed points it reads, computed there alone."""
    h, w = valid.shape
    out = np.zeros((len(pixels), 3), dtype=np.float32)
    size = 2 * step + 1
    patch = np.zeros((size, size, 3), dtype=np.float32)  # the smoothed points around a pixel, on its cross
    seen = np.zeros((size, size), dtype=np.bool_)
    rows = np.empty((2 * smooth + 1, 3), dtype=np.float32)
    cross_v = (0, 0, -step, step, 0)
    cross_u = (0, -step, 0, 0, step)
    for i in range(len(pixels)):
        v, u = pixels[i] // w, pixels[i] % w
        if not valid[v, u]:
            continue
        for k in range(5):
            qv, qu = v + cross_v[k], u + cross_u[k]
            pv, pu = step + cross_v[k], step + cross_u[k]
            seen[pv, pu] = 0 <= qv < h and 0 <= qu < w and valid[qv, qu]
            if not seen[pv, pu]:
                continue
            if smooth > 0:
                _smoothed_at(points, valid, qv, qu, smooth, max_jump, patch[pv, pu], rows)
            else:
                patch[pv, pu, 0], patch[pv, pu, 1], patch[pv, pu, 2] = points[qv, qu, 0], points[qv, qu, 1], points[qv, qu, 2]
        ok, nx, ny, nz = _normal_at(patch, seen, step, step, step, max_jump)
        if ok:
            out[i, 0], out[i, 1], out[i, 2] = nx, ny, nz
    return out


@numba.njit(cache=True, nogil=True)
def boundary_pixels(
    points: np.ndarray,
    depth: np.ndarray,
    normals: np.ndarray,
    fg: np.ndarray,
    max_jump: float,
    fold_step: int,
    cos_fold: float,
    concavity: float,
    cos_grazing: float,
) -> np.ndarray:
    """Foreground pixels on an object boundary: a relative jump of `depth` (0 = none) above `max_jump` to a
    4-neighbour, or
    a concave fold, where the normal `fold_step` px away turns by more than acos(`cos_fold`) towards it
    (the normals converge by more than `concavity` per unit distance along the line between the points), or
    a surface seen at grazing incidence (|cos| below `cos_grazing`: the ramp a sensor smears across an
    occluding edge)."""
    h, w = fg.shape
    out = np.zeros((h, w), dtype=np.bool_)
    du = (1, -1, 0, 0)
    dv = (0, 0, 1, -1)
    for v in range(h):
        for u in range(w):
            if not fg[v, u]:
                continue
            z = depth[v, u]
            for d in range(4):  # depth discontinuities to the direct neighbours
                qu, qv = u + du[d], v + dv[d]
                if 0 <= qu < w and 0 <= qv < h and depth[qv, qu] > 0:
                    if abs(depth[qv, qu] - z) > max_jump * min(z, depth[qv, qu]):
                        out[v, u] = True
            if out[v, u]:
                continue
            px, py, pz = normals[v, u, 0], normals[v, u, 1], normals[v, u, 2]
            if px == 0.0 and py == 0.0 and pz == 0.0:
                continue
            r = np.sqrt(points[v, u, 0] ** 2 + points[v, u, 1] ** 2 + z * z)
            if abs(px * points[v, u, 0] + py * points[v, u, 1] + pz * z) < cos_grazing * r:
                out[v, u] = True
                continue
            for d in range(4):  # concave folds of the surface (valleys between touching objects)
                qu, qv = u + fold_step * du[d], v + fold_step * dv[d]
                if not (0 <= qu < w and 0 <= qv < h):
                    continue
                qx, qy, qz = normals[qv, qu, 0], normals[qv, qu, 1], normals[qv, qu, 2]
                if qx == 0.0 and qy == 0.0 and qz == 0.0:
                    continue
                if px * qx + py * qy + pz * qz >= cos_fold:
                    continue
                if depth[qv, qu] <= 0 or abs(depth[qv, qu] - z) > max_jump * fold_step * z:
                    continue
                ex = points[v, u, 0] - points[qv, qu, 0]
                ey = points[v, u, 1] - points[qv, qu, 1]
                ez = points[v, u, 2] - points[qv, qu, 2]
                dist = np.sqrt(ex * ex + ey * ey + ez * ez)
                if (px - qx) * ex + (py - qy) * ey + (pz - qz) * ez < -concavity * dist:  # converging: concave
                    out[v, u] = True
                    break
    return out


@numba.njit(cache=True, nogil=True)
def grow_labels(labels: np.ndarray, fg: np.ndarray, depth: np.ndarray, max_jump: float) -> np.ndarray:
    """Labels (H, W) int32 grown breadth-first from every labelled pixel into unlabelled foreground pixels
    across 4-neighbours without a relative depth jump above `max_jump`: each goes to its nearest component."""
    h, w = labels.shape
    out = labels.copy()
    queue = np.empty(h * w, dtype=np.int64)
    head, tail = 0, 0
    for v in range(h):
        for u in range(w):
            if out[v, u] > 0:
                queue[tail] = v * w + u
                tail += 1
    du = (1, -1, 0, 0)
    dv = (0, 0, 1, -1)
    while head < tail:
        p = queue[head]
        head += 1
        v, u = p // w, p % w
        z = depth[v, u]
        for d in range(4):
            qu, qv = u + du[d], v + dv[d]
            if 0 <= qu < w and 0 <= qv < h and fg[qv, qu] and out[qv, qu] == 0:
                if abs(depth[qv, qu] - z) <= max_jump * min(z, depth[qv, qu]):
                    out[qv, qu] = out[v, u]
                    queue[tail] = qv * w + qu
                    tail += 1
    return out


@numba.njit(cache=True, nogil=True)
def fill_columns(
    points: np.ndarray, heights: np.ndarray, normal: np.ndarray, origin: np.ndarray, voxel: float,
    nx: int, ny: int, nz: int,
) -> np.ndarray:
    """Voxels on the segment from each point (N, 3) down to the plane along -`normal` (`heights` (N,) above it),
    in half-voxel steps: the solid under every visible surface of an object resting on the plane."""
    grid = np.zeros((nx, ny, nz), dtype=np.bool_)
    half = 0.5 * voxel
    for n in range(points.shape[0]):
        hgt = heights[n]
        if hgt <= 0:
            continue
        steps = int(hgt / half) + 1
        for t in range(steps + 1):
            s = min(t * half, hgt)
            fi = (points[n, 0] - normal[0] * s - origin[0]) / voxel
            fj = (points[n, 1] - normal[1] * s - origin[1]) / voxel
            fk = (points[n, 2] - normal[2] * s - origin[2]) / voxel
            if fi >= 0 and fj >= 0 and fk >= 0 and fi < nx and fj < ny and fk < nz:
                grid[int(fi), int(fj), int(fk)] = True
    return grid


@numba.njit(cache=True, nogil=True)
def _add_taps(sx: np.ndarray, sy: np.ndarray, sz: np.ndarray, sn: np.ndarray, x: np.ndarray, y: np.ndarray,
              z: np.ndarray, ok: np.ndarray, zc: np.ndarray, lim: np.ndarray, scale: float) -> None:
    """Add to the sums (sx, sy, sz) and counts `sn` of a row of pixels (centre depths `zc`) the taps (x, y, z)
    at one offset that are `ok` and within `lim` x `scale` of the centre's depth (a tap that does not count
    adds 0: no branch, so the loop runs in SIMD)."""
    for i in range(len(sx)):
        take = ok[i] & (np.abs(z[i] - zc[i]) <= lim[i] * scale)
        sx[i] += x[i] if take else 0.0
        sy[i] += y[i] if take else 0.0
        sz[i] += z[i] if take else 0.0
        sn[i] += 1.0 if take else 0.0


@numba.njit(cache=True, nogil=True)
def _smooth_pass(planes: np.ndarray, valid: np.ndarray, radius: int, max_jump: float, along_rows: bool) -> np.ndarray:
    """One pass of `smooth_points` on planar points (3, H, W): along each row (`along_rows`) or each column.
    Offsets run in the outer loop and a row's pixels in the inner one, so each pixel still sums its taps in
    order of position, as a loop over its window would."""
    _, h, w = planes.shape
    out = planes.copy()
    ok = valid.view(np.uint8)
    sums = np.empty((4, w))
    lim = np.empty(w)
    for v in range(h):
        sums[:] = 0.0
        zc = planes[2, v]
        for u in range(w):
            lim[u] = max_jump * zc[u]
        for d in range(-radius, radius + 1):
            if along_rows:
                kv, lo, hi, du = v, max(0, -d), min(w, w - d), d
            else:
                kv, lo, hi, du = v + d, 0, w, 0
                if kv < 0 or kv >= h:
                    continue
            a, b = lo + du, hi + du
            _add_taps(sums[0, lo:hi], sums[1, lo:hi], sums[2, lo:hi], sums[3, lo:hi], planes[0, kv, a:b],
                      planes[1, kv, a:b], planes[2, kv, a:b], ok[kv, a:b], zc[lo:hi], lim[lo:hi], abs(d) + 1)
        for u in range(w):
            if valid[v, u]:
                n = sums[3, u]
                out[0, v, u], out[1, v, u], out[2, v, u] = sums[0, u] / n, sums[1, u] / n, sums[2, u] / n
    return out


@numba.njit(cache=True, nogil=True)
def smooth_points(points: np.ndarray, valid: np.ndarray, radius: int, max_jump: float) -> np.ndarray:
    """Edge-aware separable box filter of an organised point map: each valid point becomes the mean of the
    valid points within `radius` px (rows, then columns) whose depth is within `max_jump` x px x depth of it."""
    h, w = valid.shape
    planes = np.empty((3, h, w), dtype=points.dtype)
    for c in range(3):
        planes[c] = points[:, :, c]
    planes = _smooth_pass(_smooth_pass(planes, valid, radius, max_jump, True), valid, radius, max_jump, False)
    out = np.empty_like(points)
    for c in range(3):
        out[:, :, c] = planes[c]
    return out


@numba.njit(cache=True, nogil=True)
def content_hash(words: np.ndarray) -> np.uint64:
    """A 64-bit FNV-1a style digest of a flat uint32 array (for cache keys, not for security): four
    interleaved lanes (independent multiply chains the CPU runs side by side), then the lanes and the length."""
    prime = np.uint64(1099511628211)
    h0 = h1 = h2 = h3 = np.uint64(14695981039346656037)
    n = words.shape[0]
    full = n - n % 4
    for i in range(0, full, 4):
        h0 = (h0 ^ np.uint64(words[i])) * prime
        h1 = (h1 ^ np.uint64(words[i + 1])) * prime
        h2 = (h2 ^ np.uint64(words[i + 2])) * prime
        h3 = (h3 ^ np.uint64(words[i + 3])) * prime
    for i in range(full, n):
        h0 = (h0 ^ np.uint64(words[i])) * prime
    for lane in (h1, h2, h3, np.uint64(n)):
        h0 = (h0 ^ lane) * prime
    return h0


@numba.njit(cache=True, nogil=True)
def nearest_surface_owner(labels: np.ndarray, values: np.ndarray, pending: np.ndarray, clean: np.ndarray,
                          foreground: np.ndarray, radius: int, max_dist: float) -> np.ndarray:
    """Owner (H, W) int32 of every `pending` pixel: the surface whose `values` (H, W, C: depth, or colour)
    it is nearest (largest channel difference), among the surfaces of the `clean` pixels within `radius`
    px, each judged by its nearest such pixel: a label of `labels` for `foreground` pixels, -1 for the
    background (table or wall). A pending pixel with no clean pixel around, or none within `max_dist`,
    keeps its label; other pixels keep theirs."""
    h, w = labels.shape
    c = values.shape[2]
    out = labels.copy()
    # surface of every pixel (0 = none: not clean, or unlabelled foreground) and where its run along the row
    # ends: the window scan below steps over runs of one surface, each judged by its pixel nearest (u, v)
    surface = np.zeros((h, w), dtype=np.int64)
    run_end = np.empty((h, w), dtype=np.int32)
    for v in range(h):
        for u in range(w):
            if clean[v, u]:
                surface[v, u] = labels[v, u] if foreground[v, u] else -1
        end = w - 1
        for u in range(w - 1, -1, -1):
            if u < w - 1 and surface[v, u] != surface[v, u + 1]:
                end = u
            run_end[v, u] = end
    cand = np.empty(16, dtype=np.int64)
    best_d2 = np.empty(16, dtype=np.int64)
    best_at = np.empty(16, dtype=np.int64)
    for v in range(h):
        for u in range(w):
            if not pending[v, u]:
                continue
            n = 0
            u0, u1 = max(u - radius, 0), min(u + radius, w - 1)
            for qv in range(max(v - radius, 0), min(v + radius + 1, h)):
                qu = u0
                while qu <= u1:
                    lab = surface[qv, qu]
                    end = min(run_end[qv, qu], u1)
                    if lab != 0:
                        nu = min(max(u, qu), end)  # the run's pixel nearest (u, v): its first to beat all others
                        d2 = (qv - v) * (qv - v) + (nu - u) * (nu - u)
                        k = 0
                        while k < n and cand[k] != lab:
                            k += 1
                        if k == n:
                            if n < 16:
                                cand[n] = lab
                                best_d2[n] = d2
                                best_at[n] = qv * w + nu
                                n += 1
                        elif d2 < best_d2[k]:
                            best_d2[k] = d2
                            best_at[k] = qv * w + nu
                    qu = end + 1
            best, best_dist = -2, max_dist
            for k in range(n):
                qv, qu = best_at[k] // w, best_at[k] % w
                dist = 0.0
                for ch in range(c):
                    dist = max(dist, abs(values[qv, qu, ch] - values[v, u, ch]))
                if dist < best_dist or (best == -2 and dist <= best_dist):
                    best, best_dist = cand[k], dist
            if best != -2:
                out[v, u] = best
    return out


@numba.njit(cache=True, nogil=True)
def _heap_push(keys: np.ndarray, items: np.ndarray, size: int, key: float, item: int) -> int:
    """Push onto the binary min-heap (`keys`, `items`) of `size` entries; returns the new size."""
    i = size
    while i > 0:
        parent = (i - 1) // 2
        if keys[parent] <= key:
            break
        keys[i], items[i] = keys[parent], items[parent]
        i = parent
    keys[i], items[i] = key, item
    return size + 1


@numba.njit(cache=True, nogil=True)
def _heap_pop(keys: np.ndarray, items: np.ndarray, size: int) -> int:
    """Remove the root of the binary min-heap of `size` entries (read it first); returns the new size."""
    size -= 1
    key, item = keys[size], items[size]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and keys[child + 1] < keys[child]:
            child += 1
        if keys[child] >= key:
            break
        keys[i], items[i] = keys[child], items[child]
        i = child
    keys[i], items[i] = key, item
    return size


@numba.njit(cache=True, nogil=True)
def nearest_seed(inside: np.ndarray, weight_u: np.ndarray, weight_v: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """The seed (flat pixel index among `seeds`) whose shortest path over the 4-connected `inside` pixels
    (H, W) reaches each pixel first, -1 where none does (Dijkstra from all seeds at once). `weight_u` (H,
    W - 1) is the cost of the step from (v, u) to (v, u + 1), `weight_v` (H - 1, W) from (v, u) to (v + 1, u),
    both ways."""
    h, w = inside.shape
    dist = np.full(h * w, np.inf)
    source = np.full(h * w, -1, dtype=np.int64)
    done = np.zeros(h * w, dtype=np.bool_)
    keys = np.empty(4 * h * w + len(seeds) + 1)
    items = np.empty(4 * h * w + len(seeds) + 1, dtype=np.int64)
    size = 0
    for s in seeds:
        if dist[s] > 0.0:
            dist[s] = 0.0
            source[s] = s
            size = _heap_push(keys, items, size, 0.0, s)
    while size:
        d, p = keys[0], items[0]
        size = _heap_pop(keys, items, size)
        if done[p]:
            continue
        done[p] = True
        v, u = p // w, p % w
        for k in range(4):
            if k == 0:
                if u + 1 >= w:
                    continue
                q, step = p + 1, weight_u[v, u]
            elif k == 1:
                if u == 0:
                    continue
                q, step = p - 1, weight_u[v, u - 1]
            elif k == 2:
                if v + 1 >= h:
                    continue
                q, step = p + w, weight_v[v, u]
            else:
                if v == 0:
                    continue
                q, step = p - w, weight_v[v - 1, u]
            if done[q] or not inside[q // w, q % w]:
                continue
            nd = d + step
            if nd < dist[q]:
                dist[q] = nd
                source[q] = source[p]
                size = _heap_push(keys, items, size, nd, q)
    return source.reshape(h, w)
