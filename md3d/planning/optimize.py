"""CHOMP-like path optimisation of the paper's Eq. 1-5 with analytic gradients and Adam (numba).

For points p_1..p_N (voxel coordinates), v_i = p_{i+1} - p_i and a_i = p_{i+2} - 2 p_{i+1} + p_i:

    L_col = sum_{i=1..N}   max(0, d_safe - SDF(p_i))                  (Eq. 1 as a linear hinge)
    L_len = sum_{i=1..N-1} ||v_i||^2                                    (Eq. 2)
    L_acc = 1/2 sum_{i=1..N-2} ||a_i||^2                                (Eq. 3)
    L_cur = 1/2 sum_{i=1..N-2} ||v_i x a_i||^2 / ((||v_i||^3)^2 + eps)  (Eq. 4, eps = 1e-6)
    L     = w_len L_len + w_cur L_cur + w_acc L_acc + w_col L_col        (Eq. 5)

The collision term is a linear hinge: zero beyond the safe distance, growing linearly with the penetration
into it -- CHOMP's obstacle cost without the quadratic blend CHOMP puts just inside d_safe (SDF sampled
trilinearly, in voxels; its gradient is the exact gradient of the trilinear interpolant). The interior points are optimised by Adam
(lr 0.1, torch's defaults beta = (0.9, 0.999), eps = 1e-8) for a fixed number of iterations; p_1 and p_N
stay where they are. Everything runs in one compiled loop: no per-iteration Python.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from md3d.planning.sdf import trilinear


@nb.njit(cache=True)
def _loss_and_grad(
    p: np.ndarray,
    sdf: np.ndarray,
    d_safe: float,
    w_len: float,
    w_acc: float,
    w_cur: float,
    w_col: float,
    eps: float,
    grad: np.ndarray,
    terms: np.ndarray,
) -> float:
    """Total loss of Eq. 5; writes dL/dp into `grad` (N, 3) and (len, acc, cur, col) into `terms`."""
    n = p.shape[0]
    grad[:, :] = 0.0
    l_len = 0.0
    l_acc = 0.0
    l_cur = 0.0
    l_col = 0.0
    for i in range(n - 1):
        for d in range(3):
            vd = p[i + 1, d] - p[i, d]
            l_len += vd * vd
            gd = 2.0 * w_len * vd
            grad[i + 1, d] += gd
            grad[i, d] -= gd
    for i in range(n - 2):
        vx = p[i + 1, 0] - p[i, 0]
        vy = p[i + 1, 1] - p[i, 1]
        vz = p[i + 1, 2] - p[i, 2]
        ax = p[i + 2, 0] - 2.0 * p[i + 1, 0] + p[i, 0]
        ay = p[i + 2, 1] - 2.0 * p[i + 1, 1] + p[i, 1]
        az = p[i + 2, 2] - 2.0 * p[i + 1, 2] + p[i, 2]
        l_acc += 0.5 * (ax * ax + ay * ay + az * az)
        # curvature: f = ||c||^2 with c = v x a, g = ||v||^6 + eps, term = f / (2 g)
        cx = vy * az - vz * ay
        cy = vz * ax - vx * az
        cz = vx * ay - vy * ax
        f = cx * cx + cy * cy + cz * cz
        v2 = vx * vx + vy * vy + vz * vz
        g = v2 * v2 * v2 + eps
        l_cur += 0.5 * f / g
        # d f / d v = 2 a x c ; d f / d a = 2 c x v ; d g / d v = 6 ||v||^4 v
        k = 0.5 * w_cur / g
        kg = 0.5 * w_cur * f / (g * g) * 6.0 * v2 * v2
        dvx = k * 2.0 * (ay * cz - az * cy) - kg * vx
        dvy = k * 2.0 * (az * cx - ax * cz) - kg * vy
        dvz = k * 2.0 * (ax * cy - ay * cx) - kg * vz
        dax = k * 2.0 * (cy * vz - cz * vy) + w_acc * ax
        day = k * 2.0 * (cz * vx - cx * vz) + w_acc * ay
        daz = k * 2.0 * (cx * vy - cy * vx) + w_acc * az
        # v_i = p_{i+1} - p_i ; a_i = p_{i+2} - 2 p_{i+1} + p_i
        grad[i, 0] += -dvx + dax
        grad[i, 1] += -dvy + day
        grad[i, 2] += -dvz + daz
        grad[i + 1, 0] += dvx - 2.0 * dax
        grad[i + 1, 1] += dvy - 2.0 * day
        grad[i + 1, 2] += dvz - 2.0 * daz
        grad[i + 2, 0] += dax
        grad[i + 2, 1] += day
        grad[i + 2, 2] += daz
    gs = np.empty(3, dtype=np.float64)
    for i in range(n):
        value = trilinear(sdf, p[i, 0], p[i, 1], p[i, 2], gs)
        if value < d_safe:
            l_col += d_safe - value
            grad[i, 0] -= w_col * gs[0]
            grad[i, 1] -= w_col * gs[1]
            grad[i, 2] -= w_col * gs[2]
    terms[0] = l_len
    terms[1] = l_acc
    terms[2] = l_cur
    terms[3] = l_col
    return w_len * l_len + w_acc * l_acc + w_cur * l_cur + w_col * l_col


@nb.njit(cache=True)
def _adam(
    p0: np.ndarray,
    sdf: np.ndarray,
    d_safe: float,
    w_len: float,
    w_acc: float,
    w_cur: float,
    w_col: float,
    eps: float,
    iterations: int,
    lr: float,
) -> np.ndarray:
    p = p0.copy()
    n = p.shape[0]
    grad = np.zeros_like(p)
    m = np.zeros_like(p)
    v = np.zeros_like(p)
    terms = np.zeros(4)
    b1 = 0.9
    b2 = 0.999
    b1t = 1.0
    b2t = 1.0
    for _ in range(iterations):
        _loss_and_grad(p, sdf, d_safe, w_len, w_acc, w_cur, w_col, eps, grad, terms)
        b1t *= b1
        b2t *= b2
        for i in range(1, n - 1):
            for d in range(3):
                gd = grad[i, d]
                m[i, d] = b1 * m[i, d] + (1.0 - b1) * gd
                v[i, d] = b2 * v[i, d] + (1.0 - b2) * gd * gd
                p[i, d] -= lr * (m[i, d] / (1.0 - b1t)) / (np.sqrt(v[i, d] / (1.0 - b2t)) + 1e-8)
    return p


def num_points(length_vox: float, max_points: int) -> int:
    """Points to resample a path of `length_vox` voxels to: `max_points`, but no closer than ~1 voxel apart.

    Adam moves points by about lr = 0.1 voxel per step whatever the gradient's scale, so points much closer
    than a voxel would jitter relative to their spacing; the paper optimises the A* points (1 voxel apart).
    """
    return int(max(3, min(max_points, np.ceil(length_vox) + 1)))


def _prepare(points: np.ndarray, sdf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (
        np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3),
        np.ascontiguousarray(sdf, dtype=np.float32),
    )


def trajectory_loss(
    points: np.ndarray,
    sdf: np.ndarray,
    safe_distance: float,
    *,
    w_len: float,
    w_acc: float,
    w_cur: float,
    w_col: float,
    eps: float,
) -> tuple[float, np.ndarray, dict[str, float]]:
    """Eq. 5 at `points` (N, 3) in voxel coordinates: (total, gradient (N, 3), unweighted terms).

    The weights have no defaults here: `PlannerConfig` (conf/planner/) is their one source."""
    p, field = _prepare(points, sdf)
    grad = np.zeros_like(p)
    terms = np.zeros(4)
    total = _loss_and_grad(
        p, field, float(safe_distance), float(w_len), float(w_acc), float(w_cur), float(w_col), float(eps),
        grad, terms,
    )
    return float(total), grad, dict(zip(("len", "acc", "cur", "col"), terms.tolist(), strict=True))


def optimize_path(
    points: np.ndarray,
    sdf: np.ndarray,
    safe_distance: float,
    *,
    w_len: float,
    w_acc: float,
    w_cur: float,
    w_col: float,
    eps: float,
    iterations: int,
    lr: float,
) -> np.ndarray:
    """Run Adam on Eq. 5 for `iterations` steps with both endpoints fixed; returns the new (N, 3) points.

    No defaults: the planner passes its `PlannerConfig` (the one source of the weights and Adam settings)."""
    p, field = _prepare(points, sdf)
    if len(p) < 3 or iterations <= 0:
        return p.copy()
    return _adam(
        p, field, float(safe_distance), float(w_len), float(w_acc), float(w_cur), float(w_col), float(eps),
        int(iterations), float(lr),
    )
