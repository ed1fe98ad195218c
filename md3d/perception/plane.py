"""The support plane (table) under the scene, fitted by RANSAC, which tells perception where "up" is."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from md3d.errors import PerceptionError
from md3d.perception.pointmap import PointMap

if TYPE_CHECKING:
    from md3d.perception.grid_config import GridConfig

ROW_BLOCK = 32  # rows of a point map per block in Plane.distance


@dataclass(frozen=True)
class Plane:
    """Plane n.x + d = 0 with unit normal n pointing to the camera's side ("up" for a table seen from above)."""

    normal: np.ndarray
    offset: float
    inliers: int = 0
    noise: float = 0.0  # sensor noise of its inliers: robust std of the residual / depth^2 (0 = unknown)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of points (..., 3) to the plane, positive on the camera's side. A point map
        (H, W, 3) goes in blocks of rows (the same products, without a float64 copy of the whole map)."""
        pts = np.asarray(points)
        if pts.ndim != 3 or pts.shape[0] <= ROW_BLOCK:
            return np.asarray(points, dtype=np.float64) @ self.normal + self.offset
        out = np.empty(pts.shape[:-1])
        block = np.empty((ROW_BLOCK, *pts.shape[1:]))
        for i in range(0, pts.shape[0], ROW_BLOCK):
            rows = block[: min(ROW_BLOCK, pts.shape[0] - i)]
            rows[...] = pts[i:i + len(rows)]
            np.matmul(rows, self.normal, out=out[i:i + len(rows)])
        out += self.offset
        return out

    def basis(self) -> tuple[np.ndarray, np.ndarray]:
        """Two unit vectors spanning the plane, with the normal a right-handed frame."""
        n = self.normal
        e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        return e1, np.cross(n, e1)

    def project(self, points: np.ndarray) -> np.ndarray:
        """Orthogonal projection of points (..., 3) onto the plane."""
        p = np.asarray(points, dtype=np.float64)
        return p - self.distance(p)[..., None] * self.normal


def _oriented(normal: np.ndarray, offset: float, inliers: int) -> Plane:
    normal = np.asarray(normal, dtype=np.float64)
    norm = float(np.linalg.norm(normal))
    normal, offset = normal / norm, float(offset) / norm
    if offset < 0:  # the camera (origin) must be on the positive side
        normal, offset = -normal, -offset
    return Plane(normal=normal, offset=offset, inliers=inliers)


def ransac_plane(
    points: np.ndarray, distance: float, iterations: int, rng: np.random.Generator
) -> tuple[np.ndarray, float, np.ndarray]:
    """Best plane (normal, offset, inlier mask) of `iterations` random 3-point hypotheses, refitted by SVD."""
    from md3d.perception._kernels import count_inliers

    idx = rng.integers(0, len(points), size=(iterations, 3))
    a, b, c = points[idx[:, 0]], points[idx[:, 1]], points[idx[:, 2]]
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-12
    if not ok.any():
        raise PerceptionError("support plane: the points are degenerate (all on a line)")
    normals = normals[ok] / norms[ok, None]
    offsets = -np.einsum("ij,ij->i", normals, a[ok])
    counts = count_inliers(points, normals, offsets, float(distance))
    best = int(np.argmax(counts))
    normal, offset = normals[best], float(offsets[best])
    for _ in range(2):  # least-squares refit on the inliers, then re-select them
        inliers = np.abs(points @ normal + offset) < distance
        if inliers.sum() < 3:
            break
        centroid = points[inliers].mean(axis=0)
        normal = np.linalg.svd(points[inliers] - centroid, full_matrices=False)[2][-1]
        offset = -float(normal @ centroid)
    return normal, offset, np.abs(points @ normal + offset) < distance


def fit_planes(
    points: np.ndarray,
    distance: float,
    num_planes: int = 3,
    iterations: int = 500,
    max_points: int = 1000,
    min_inlier_fraction: float = 0.05,
    seed: int = 0,
) -> list[Plane]:
    """Up to `num_planes` dominant planes, largest first, by sequential RANSAC on a seeded subsample.

    md3d's own vectorised RANSAC: Open3D's multithreaded segment_plane returned different planes from run
    to run with the same seed, and a seed must fix every result.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) < 3:
        raise PerceptionError("support plane: fewer than 3 valid points in the scene")
    rng = np.random.default_rng(seed)
    if len(pts) > max_points:
        pts = pts[rng.choice(len(pts), max_points, replace=False)]
    planes: list[Plane] = []
    remaining = pts
    min_inliers = max(3, int(min_inlier_fraction * len(pts)))
    for _ in range(num_planes):
        if len(remaining) < min_inliers:
            break
        normal, offset, inliers = ransac_plane(remaining, distance, iterations, rng)
        if inliers.sum() < min_inliers:
            break
        planes.append(_oriented(normal, offset, int(inliers.sum())))
        remaining = remaining[~inliers]
    if not planes:
        raise PerceptionError("support plane: RANSAC found no plane; is there a table in view?")
    return planes


def choose_support_plane(
    planes: list[Plane],
    up_hint: np.ndarray = np.array([0.0, -1.0, 0.0]),
    max_tilt_deg: float = 60.0,
    above: np.ndarray | None = None,
    min_height: float = 0.0,
) -> Plane:
    """The support plane: among planes facing roughly `up_hint`, the one under the point `above` (if given).

    A point lying on a facing plane (within `min_height`) is on that support itself (a click on the table);
    otherwise the nearest facing plane below it wins. Without a reference point (or with none below it) the
    largest facing plane wins; with no facing plane the largest plane.
    """
    up = np.asarray(up_hint, dtype=np.float64)
    up = up / np.linalg.norm(up)
    cos_tilt = np.cos(np.deg2rad(max_tilt_deg))
    facing = [p for p in planes if abs(float(p.normal @ up)) >= cos_tilt] or planes[:1]
    if above is not None:
        heights = [(float(p.distance(above)), p) for p in facing]
        on = [(abs(h), p) for h, p in heights if abs(h) <= min_height]
        if on:
            return min(on, key=lambda hp: hp[0])[1]
        below = [(h, p) for h, p in heights if h > min_height]
        if below:
            return min(below, key=lambda hp: hp[0])[1]
    return facing[0]


def dominant_direction(
    normals: np.ndarray,
    up_hint: np.ndarray,
    tolerance_deg: float = 15.0,
    iterations: int = 300,
    tie_ratio: float = 0.6,
    seed: int = 0,
) -> tuple[np.ndarray, int]:
    """The most common surface orientation among unit `normals` (N, 3) and how many share it ("horizontal"
    judged from the scene itself); `up_hint` only breaks a near tie (the runner-up has >= `tie_ratio` of the
    count) between the two most common orientations."""
    rng = np.random.default_rng(seed)
    cos_tol = np.cos(np.deg2rad(tolerance_deg))
    found: list[tuple[np.ndarray, int]] = []
    remaining = normals
    for _ in range(2):
        if len(remaining) < 3:
            break
        cand = remaining[rng.choice(len(remaining), min(iterations, len(remaining)), replace=False)]
        probe = remaining[:: max(1, len(remaining) // 4000)]  # scoring on a strided subset is as good, and fast
        counts = ((probe @ cand.T) > cos_tol).sum(axis=0)
        d = cand[int(np.argmax(counts))].astype(np.float64)
        for _ in range(3):  # mean shift to the centre of the cluster
            near = remaining[(remaining @ d) > cos_tol]
            if len(near) == 0:
                break
            d = near.mean(axis=0).astype(np.float64)
            d /= np.linalg.norm(d)
        found.append((d, int(((remaining @ d) > cos_tol).sum())))
        remaining = remaining[np.abs(remaining @ d) < np.cos(np.deg2rad(2 * tolerance_deg))]
    if not found:
        raise PerceptionError("support plane: the point map has no surface with a usable normal")
    up = np.asarray(up_hint, dtype=np.float64)
    up = up / np.linalg.norm(up)
    best = found[0]
    if len(found) == 2 and found[1][1] >= tie_ratio * found[0][1] and found[1][0] @ up > found[0][0] @ up:
        best = found[1]
    return best


def parallel_planes(
    points: np.ndarray, normal: np.ndarray, band: float, max_planes: int = 4, min_share: float = 0.05
) -> tuple[list[Plane], list[np.ndarray]]:
    """Planes facing along `normal` through `points` (N, 3) (already filtered to that orientation), largest
    first: peaks of the offset histogram, each refined by least squares within `band`; and each plane's
    inlier mask over `points`."""
    n = np.asarray(normal, dtype=np.float64)
    pts = np.asarray(points, dtype=np.float64)
    offsets = -(pts @ n)
    planes: list[Plane] = []
    masks: list[np.ndarray] = []
    free = np.ones(len(pts), dtype=bool)
    first = 0
    for _ in range(max_planes):
        if free.sum() < 3:
            break
        lo, hi = float(offsets[free].min()), float(offsets[free].max())
        bins = max(1, int(np.ceil((hi - lo) / (band / 2))) + 1)
        hist = np.bincount(((offsets[free] - lo) / (band / 2)).astype(np.int64), minlength=bins)
        window = hist + np.concatenate([hist[1:], [0]])  # counts within one band
        peak = int(np.argmax(window))
        if window[peak] < 3 or window[peak] < min_share * first:
            break
        centre = lo + (peak + 1) * band / 2
        plane_n, plane_d = n, centre
        inl = free & (np.abs(pts @ plane_n + plane_d) < band)
        for _ in range(3):  # least-squares refit on the inliers, then re-select them
            if inl.sum() < 3:
                break
            c = pts[inl].mean(axis=0)
            fit = np.linalg.svd(pts[inl] - c, full_matrices=False)[2][-1]
            plane_n = fit if fit @ n > 0 else -fit
            plane_d = -float(plane_n @ c)
            inl = free & (np.abs(pts @ plane_n + plane_d) < band)
        if inl.sum() < 3 or inl.sum() < min_share * first:
            free &= ~(np.abs(offsets - centre) < band)
            continue
        first = first or int(inl.sum())
        planes.append(_oriented(plane_n, plane_d, int(inl.sum())))
        masks.append(inl)
        free &= ~inl
    return planes, masks


def pick_support(planes: list[Plane], local: list[int], above: np.ndarray | None, band: float) -> Plane:
    """The plane the point `above` rests on: a click on the largest plane (table) is on it; otherwise the
    plane below the point with the most inliers near the click (`local`) wins, so a small plane through
    object tops or a far floor loses to the table around the object."""
    if above is None:
        return planes[0]
    heights = [float(p.distance(above)) for p in planes]
    on = [i for i, h in enumerate(heights) if abs(h) <= band]
    below = [i for i, h in enumerate(heights) if h > band]
    if on:
        i = max(on, key=lambda k: planes[k].inliers)
        if not any(planes[k].inliers > planes[i].inliers for k in below):
            return planes[i]
    if below:
        return planes[max(below, key=lambda k: (local[k], -heights[k]))]
    return planes[0]


def support_plane(
    pm: PointMap,
    valid: np.ndarray,
    cfg: GridConfig,
    above: np.ndarray | None = None,
    click: tuple[float, float] | None = None,
    normals: np.ndarray | None = None,
) -> tuple[Plane, list[Plane]]:
    """The support plane of a filtered point map for any camera angle, and every plane parallel to it.

    "Up" is the scene's most common surface normal (table, object tops), not a fixed camera direction; the
    planes along it are the histogram peaks of their offsets with an inlier band of `cfg.plane_band` x
    depth; the support is the one the click's point `above` rests on (`pick_support`).
    """
    from md3d.perception.surface import NORMAL_SMOOTH, NORMAL_STEP, pixel_step, sampled_normals

    h, w = valid.shape
    idx = np.flatnonzero(valid)
    if len(idx) > cfg.plane_samples:
        idx = idx[:: int(np.ceil(len(idx) / cfg.plane_samples))]
    if normals is None:  # the sampled pixels' normals only
        at = sampled_normals(pm.points, valid, idx, pixel_step(w, NORMAL_STEP), pixel_step(w, NORMAL_SMOOTH))
    else:
        at = normals.reshape(-1, 3)[idx]
    has = np.abs(at).sum(axis=1) > 0  # pixels with a surface normal
    idx = idx[has]
    if len(idx) < 10:
        raise PerceptionError("support plane: fewer than 10 valid points with a surface normal in the scene")
    nrm = at[has].astype(np.float64)
    up, _ = dominant_direction(nrm, np.asarray(cfg.up_hint), cfg.normal_tolerance_deg, cfg.plane_iterations,
                               cfg.up_tie_ratio, cfg.seed)
    facing = (nrm @ up) > np.cos(np.deg2rad(cfg.normal_tolerance_deg))
    pts = pm.points.reshape(-1, 3)[idx[facing]].astype(np.float64)
    band = cfg.plane_band * float(np.median(pts[:, 2]))
    planes, masks = parallel_planes(pts, up, band, cfg.num_planes, cfg.min_plane_share)
    if not planes:
        raise PerceptionError("support plane: no plane found; is there a table in view?")
    if click is not None:
        vv, uu = np.divmod(idx[facing], w)
        radius2 = (cfg.local_radius * np.hypot(h, w)) ** 2
        near = (uu - click[0]) ** 2 + (vv - click[1]) ** 2 < radius2
        local = [int((m & near).sum()) for m in masks]
    else:
        local = [p.inliers for p in planes]
    at = cfg.plane_band * float(above[2]) if above is not None else band
    chosen = pick_support(planes, local, above, at)
    k = next(i for i, p in enumerate(planes) if p is chosen)
    inl = masks[k]
    noise = 1.4826 * float(np.median(np.abs(planes[k].distance(pts[inl])) / pts[inl, 2] ** 2))
    support = Plane(planes[k].normal, planes[k].offset, planes[k].inliers, noise)
    # Large planes across "up" (walls, panels) are background for the segmenters: RANSAC on the points off
    # every parallel plane, kept when at least `background_share` as large as the support.
    sample = pm.points.reshape(-1, 3)[idx].astype(np.float64)
    bands = cfg.plane_band * sample[:, 2]
    rest = np.ones(len(sample), dtype=bool)
    for p in planes:
        rest &= np.abs(p.distance(sample)) >= bands
    support_count = int((np.abs(support.distance(sample)) < bands).sum())
    walls: list[Plane] = []
    if rest.sum() >= max(10, cfg.background_share * support_count):
        found = fit_planes(sample[rest], cfg.plane_band * float(np.median(sample[rest, 2])), 2, cfg.plane_iterations,
                           max_points=4000, seed=cfg.seed, min_inlier_fraction=0.05)
        scale = rest.sum() / min(int(rest.sum()), 4000)  # fit_planes counts on its subsample
        walls = [Plane(p.normal, p.offset, int(p.inliers * scale)) for p in found
                 if p.inliers * scale >= cfg.background_share * support_count and abs(float(p.normal @ up)) < 0.5]
    support = Plane(support.normal, support.offset, support_count, noise)
    return support, [support] + planes[:k] + planes[k + 1:] + walls
