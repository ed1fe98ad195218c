"""From a filtered point map to the occupancy grid: bounds, voxelising, densifying, and the unknown space."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from md3d.errors import InputError, PerceptionError
from md3d.perception.grid_config import GridConfig
from md3d.perception.plane import Plane
from md3d.perception.pointmap import PointMap


def grid_frame(
    points: np.ndarray,
    shape: Sequence[int] = (64, 64, 64),
    bounds: Sequence[Sequence[float]] | None = None,
    margin: float = 0.1,
    percentile: Sequence[float] = (1.0, 99.0),
) -> tuple[np.ndarray, float]:
    """Grid origin (3,) and cubic voxel size covering `bounds` or the points' robust box plus a margin."""
    shape_arr = np.asarray(shape, dtype=np.float64)
    if bounds is not None:
        b = np.asarray(bounds, dtype=np.float64)
        if b.shape != (2, 3) or not np.all(b[1] > b[0]):
            raise InputError(f"grid.bounds: expected [[xmin,ymin,zmin],[xmax,ymax,zmax]] with max > min, got {bounds}")
        lo, hi = b
    else:
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(pts) == 0:
            raise PerceptionError("occupancy: no valid point left after filtering")
        lo, hi = np.percentile(pts, list(percentile), axis=0)
        pad = margin * (hi - lo)
        lo, hi = lo - pad, hi + pad
    voxel_size = float(np.max((hi - lo) / shape_arr))
    if not np.isfinite(voxel_size) or voxel_size <= 0:
        raise PerceptionError("occupancy: the scene's points have no extent (all at one spot)")
    origin = (lo + hi) / 2 - voxel_size * shape_arr / 2
    return origin, voxel_size


def workspace_frame(
    points: np.ndarray, plane: Plane, object_radius: float, cfg: GridConfig
) -> tuple[np.ndarray, float]:
    """Grid origin and voxel size around the workspace: the box, in the support plane's frame, of `points`
    (the clicked object's box, target, grasp and gripper start) plus a margin, from just under the plane up
    past the highest of them; so a desk gets ~1 cm voxels however large the room behind it is."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    e1, e2 = plane.basis()
    frame = np.stack([e1, e2, plane.normal])
    local = np.stack([pts @ e1, pts @ e2, plane.distance(pts)], axis=1)
    lo, hi = local.min(axis=0), local.max(axis=0)
    span = float(np.max(hi[:2] - lo[:2]))
    pad = max(cfg.workspace_margin * span, cfg.workspace_min_margin * float(object_radius))
    if not np.isfinite(pad) or pad <= 0:
        raise PerceptionError("occupancy: the clicked points have no extent to fit a workspace grid around")
    lo = np.array([lo[0] - pad, lo[1] - pad, min(lo[2], 0.0) - 0.25 * pad])
    hi = np.array([hi[0] + pad, hi[1] + pad, max(hi[2], 0.0) + pad])
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    # local (a, b, height) -> camera: the plane's point nearest the camera plus the in-plane/normal offsets
    cam = corners @ frame - plane.offset * plane.normal
    return grid_frame(cam, cfg.shape, bounds=[cam.min(axis=0).tolist(), cam.max(axis=0).tolist()])


def voxelise(
    points: np.ndarray,
    origin: np.ndarray,
    voxel_size: float,
    shape: Sequence[int],
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """Boolean grid marking every voxel that holds at least one point of `points` (..., 3) [where `mask`]."""
    from md3d.perception._kernels import voxelise_flat

    flat = np.ascontiguousarray(points).reshape(-1, 3)
    if flat.dtype not in (np.float32, np.float64):
        flat = flat.astype(np.float64)
    keep = np.ones(len(flat), dtype=bool) if mask is None else np.ascontiguousarray(mask).reshape(-1)
    nx, ny, nz = (int(s) for s in shape)
    return voxelise_flat(flat, keep, np.asarray(origin, dtype=flat.dtype), 1.0 / voxel_size, nx, ny, nz)


def extrude(surface: np.ndarray, origin: np.ndarray, voxel_size: float, k: int) -> np.ndarray:
    """Surface voxels plus `k` voxels behind each one along its camera ray (the camera is at the origin)."""
    from md3d.perception._kernels import extrude_rays

    if k <= 0:
        return surface.copy()
    # Half-voxel steps so a diagonal ray cannot skip a voxel it crosses.
    return extrude_rays(np.ascontiguousarray(surface), np.asarray(origin, dtype=np.float64), float(voxel_size), 2 * k)


def unknown_space(
    depth: np.ndarray,
    K: np.ndarray,
    origin: np.ndarray,
    voxel_size: float,
    shape: Sequence[int],
    behind: float,
) -> np.ndarray:
    """Voxels the camera cannot see: more than `behind` metres past the observed surface, or with no depth.

    Voxels outside the image or behind the camera count as unknown too.
    """
    from md3d.perception._kernels import hidden_voxels

    nx, ny, nz = (int(n) for n in shape)
    d = np.ascontiguousarray(depth, dtype=np.float32)
    K = np.ascontiguousarray(K, dtype=np.float64)
    return hidden_voxels(d, K, np.asarray(origin, dtype=np.float64), float(voxel_size), nx, ny, nz, float(behind))


def poisson_points(
    points: np.ndarray,
    voxel_size: float,
    depth: int = 8,
    density_quantile: float = 0.05,
    num_samples: int | None = None,
    seed: int = 0,
) -> np.ndarray:
    """Points resampled from an Open3D Poisson surface of the cloud (low-density, extrapolated parts trimmed).

    Open3D's Poisson reconstruction is not bit-reproducible (it varies run to run even on one thread), so
    this optional path is not exactly deterministic; the default extrusion path is.
    """
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    pcd = pcd.voxel_down_sample(voxel_size / 2)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel_size, max_nn=30))
    pcd.orient_normals_towards_camera_location(np.zeros(3))
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        mesh, densities = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pcd, depth=depth)
    densities = np.asarray(densities)
    if len(densities) == 0:
        return np.asarray(pcd.points)
    mesh.remove_vertices_by_mask(densities < np.quantile(densities, density_quantile))
    if len(mesh.triangles) == 0:
        return np.asarray(pcd.points)
    return sample_triangles(np.asarray(mesh.vertices), np.asarray(mesh.triangles), voxel_size, num_samples, seed)


def sample_triangles(
    vertices: np.ndarray, triangles: np.ndarray, voxel_size: float, n: int | None = None, seed: int = 0
) -> np.ndarray:
    """Points spread uniformly over a triangle mesh's surface from a seeded generator; by default about eight
    per voxel-sized patch of area, so every voxel the surface crosses gets some.

    (Open3D's sample_points_uniformly ignores its global seed.)
    """
    rng = np.random.default_rng(seed)
    a, b, c = (vertices[triangles[:, i]] for i in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    if n is None:
        n = int(min(max(8 * area.sum() / voxel_size**2, 1000), 2_000_000))
    pick = rng.choice(len(area), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s1 = np.sqrt(r1)
    w0, w1, w2 = 1 - s1, s1 * (1 - r2), s1 * r2
    return w0[:, None] * a[pick] + w1[:, None] * b[pick] + w2[:, None] * c[pick]


@dataclass
class Occupancy:
    """Occupied and unknown voxels of one view, on a grid placed at `origin` with cubic `voxel_size`."""

    occupied: np.ndarray
    unknown: np.ndarray
    origin: np.ndarray
    voxel_size: float


def scene_frame(pm: PointMap, valid: np.ndarray, cfg: GridConfig) -> tuple[np.ndarray, float]:
    """Grid origin and voxel size from `cfg.bounds`, else the robust box of every valid point plus a margin."""
    flat = pm.points.reshape(-1, 3)
    idx = np.flatnonzero(valid)
    if len(idx) < 10:
        raise PerceptionError(f"occupancy: only {len(idx)} valid points after filtering; check the depth input")
    step = max(1, len(idx) // 20000)  # percentiles of a strided subsample are as robust and much cheaper
    return grid_frame(flat[idx[::step]], cfg.shape, cfg.bounds, cfg.margin, cfg.percentile)


def complete_to_plane(points: np.ndarray, plane: Plane, origin: np.ndarray, voxel_size: float,
                      shape: Sequence[int]) -> np.ndarray:
    """Voxels of the solid columns from each point (N, 3) above `plane` down to it along its normal."""
    from md3d.perception._kernels import fill_columns

    pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    nx, ny, nz = (int(s) for s in shape)
    return fill_columns(pts, plane.distance(pts), np.ascontiguousarray(plane.normal, dtype=np.float64),
                        np.asarray(origin, dtype=np.float64), float(voxel_size), nx, ny, nz)


def voxel_centres(grid: np.ndarray, origin: np.ndarray, voxel_size: float) -> np.ndarray:
    """Camera-frame centres (N, 3) of the set voxels of `grid`."""
    return np.asarray(origin) + (np.argwhere(grid) + 0.5) * voxel_size


def occupancy_from_pointmap(
    pm: PointMap,
    valid: np.ndarray,
    cfg: GridConfig,
    frame: tuple[np.ndarray, float] | None = None,
    plane: Plane | None = None,
) -> Occupancy:
    """Occupied voxels densified as `cfg.densify` says, and the unknown space behind surfaces, on the grid
    `frame` (origin, voxel size; default `scene_frame`). `densify=column` needs the support `plane`."""
    flat = pm.points.reshape(-1, 3)
    idx = np.flatnonzero(valid)
    origin, vs = scene_frame(pm, valid, cfg) if frame is None else frame
    occupied = voxelise(pm.points, origin, vs, cfg.shape, valid)
    if cfg.densify == "extrude":
        occupied = extrude(occupied, origin, vs, cfg.extrude)
    elif cfg.densify == "column":
        if plane is None:
            raise InputError("grid.densify=column: needs the support plane")
        occupied |= complete_to_plane(voxel_centres(occupied, origin, vs), plane, origin, vs, cfg.shape)
    elif cfg.densify == "poisson":
        resampled = poisson_points(flat[idx], vs, cfg.poisson_depth, cfg.poisson_density_quantile, seed=cfg.seed)
        occupied |= voxelise(resampled, origin, vs, cfg.shape)
    behind = (cfg.extrude + 0.5) * vs
    unknown = unknown_space(np.where(valid, pm.points[..., 2], 0.0), pm.K, origin, vs, cfg.shape, behind)
    return Occupancy(occupied=occupied, unknown=unknown & ~occupied, origin=origin, voxel_size=vs)
