"""The support plane (table) under the scene, fitted by RANSAC, which tells perception where "up" is."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from md3d.errors import PerceptionError
from md3d.perception.pointmap import PointMap

if TYPE_CHECKING:
    from md3d.perception.occupancy import GridConfig


@dataclass(frozen=True)
class Plane:
    """Plane n.x + d = 0 with unit normal n pointing to the camera's side ("up" for a table seen from above)."""

    normal: np.ndarray
    offset: float
    inliers: int = 0

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of points (..., 3) to the plane, positive on the camera's side."""
        return np.asarray(points, dtype=np.float64) @ self.normal + self.offset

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


def support_plane(
    pm: PointMap, valid: np.ndarray, cfg: GridConfig, voxel_size: float, above: np.ndarray | None = None
) -> tuple[Plane, list[Plane]]:
    """The support plane of a filtered point map with the `grid:` settings (distances in voxels), and every
    dominant plane found (walls and panels among them)."""
    idx = np.flatnonzero(valid)
    if len(idx) > 4 * 1000:  # gather a strided subset first: RANSAC needs a thousand or so points
        idx = idx[:: len(idx) // (4 * 1000)]
    pts = pm.points.reshape(-1, 3)[idx]
    distance = cfg.plane_distance * voxel_size
    planes = fit_planes(pts, distance, cfg.num_planes, cfg.plane_iterations, seed=cfg.seed)
    return choose_support_plane(planes, np.asarray(cfg.up_hint), cfg.max_tilt_deg, above, distance), planes
