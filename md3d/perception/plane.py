"""The support plane (table) under the scene, fitted with Open3D RANSAC, which tells perception where "up" is."""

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


def fit_planes(
    points: np.ndarray,
    distance: float,
    num_planes: int = 3,
    iterations: int = 500,
    max_points: int = 1000,
    min_inlier_fraction: float = 0.05,
    probability: float = 0.999,
    seed: int = 0,
) -> list[Plane]:
    """Up to `num_planes` dominant planes, largest first, by sequential Open3D RANSAC on a subsample."""
    import open3d as o3d

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) < 3:
        raise PerceptionError("support plane: fewer than 3 valid points in the scene")
    rng = np.random.default_rng(seed)
    if len(pts) > max_points:
        pts = pts[rng.integers(0, len(pts), max_points)]
    o3d.utility.random.seed(seed)
    planes: list[Plane] = []
    remaining = pts
    min_inliers = max(3, int(min_inlier_fraction * len(pts)))
    for _ in range(num_planes):
        if len(remaining) < min_inliers:
            break
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(remaining))
        model, idx = pcd.segment_plane(
            distance_threshold=distance, ransac_n=3, num_iterations=iterations, probability=probability
        )
        if len(idx) < min_inliers:
            break
        planes.append(_oriented(np.asarray(model[:3]), model[3], len(idx)))
        keep = np.ones(len(remaining), dtype=bool)
        keep[np.asarray(idx, dtype=np.int64)] = False
        remaining = remaining[keep]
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
    """The support plane: among planes facing roughly `up_hint`, the nearest one below `above` (if given).

    Without a reference point (or when none lies below it) the largest up-facing plane wins; with no
    up-facing plane the largest plane.
    """
    up = np.asarray(up_hint, dtype=np.float64)
    up = up / np.linalg.norm(up)
    cos_tilt = np.cos(np.deg2rad(max_tilt_deg))
    facing = [p for p in planes if abs(float(p.normal @ up)) >= cos_tilt] or planes[:1]
    if above is not None:
        below = [(float(p.distance(above)), p) for p in facing]
        below = [(h, p) for h, p in below if h > min_height]
        if below:
            return min(below, key=lambda hp: hp[0])[1]
    return facing[0]


def support_plane(
    pm: PointMap, valid: np.ndarray, cfg: GridConfig, voxel_size: float, above: np.ndarray | None = None
) -> Plane:
    """The support plane of a filtered point map with the `grid:` settings (distances in voxels)."""
    idx = np.flatnonzero(valid)
    if len(idx) > 1000:  # subsample indices before gathering points: RANSAC needs a few thousand at most
        idx = idx[np.random.default_rng(cfg.seed).integers(0, len(idx), 1000)]
    pts = pm.points.reshape(-1, 3)[idx]
    distance = cfg.plane_distance * voxel_size
    planes = fit_planes(pts, distance, cfg.num_planes, cfg.plane_iterations, seed=cfg.seed)
    return choose_support_plane(planes, np.asarray(cfg.up_hint), cfg.max_tilt_deg, above, distance)
