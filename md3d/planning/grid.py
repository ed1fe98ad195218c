"""The occupancy grid: a boolean voxel grid with its placement in the world, built from points or loaded."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from md3d.errors import InputError
from md3d.utils.atomic import write_npz_atomic

_RESERVED_KEYS = ("occupied", "origin", "voxel_size")


@dataclass(eq=False)  # array fields: identity equality, no elementwise ambiguity
class OccupancyGrid:
    """Boolean occupancy on an axis-aligned grid of cubic voxels.

    `origin` is the world position of the grid's minimum corner, so voxel (i, j, k) spans
    `origin + [i, i+1) * voxel_size` (and likewise for j, k) and its centre is at `origin + (ijk + 0.5) *
    voxel_size`. Float voxel indices put integer values at voxel centres. `extras` holds optional arrays
    saved alongside the grid (e.g. an `unknown` or `object_voxels` mask of the same shape).
    """

    occupied: np.ndarray
    origin: np.ndarray
    voxel_size: float
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        occupied = np.asarray(self.occupied)
        if occupied.ndim != 3 or min(occupied.shape) < 1:
            raise InputError(f"occupied: expected a non-empty 3D array, got shape {occupied.shape}")
        if occupied.dtype != bool:
            if not np.isin(occupied, (0, 1)).all():
                raise InputError("occupied: expected a boolean array (or 0/1 values)")
            occupied = occupied.astype(bool)
        origin = np.asarray(self.origin, dtype=np.float64).reshape(-1)
        if origin.shape != (3,) or not np.isfinite(origin).all():
            raise InputError(f"origin: expected 3 finite numbers, got {self.origin!r}")
        voxel_size = float(self.voxel_size)
        if not np.isfinite(voxel_size) or voxel_size <= 0:
            raise InputError(f"voxel_size: expected a positive number, got {self.voxel_size!r}")
        self.occupied = np.ascontiguousarray(occupied)
        self.origin = origin
        self.voxel_size = voxel_size
        self.extras = {str(k): np.asarray(v) for k, v in dict(self.extras).items()}
        clash = set(self.extras) & set(_RESERVED_KEYS)
        if clash:
            raise InputError(f"extras: keys {sorted(clash)} are reserved for the grid itself")

    @property
    def shape(self) -> tuple[int, int, int]:
        """Number of voxels along each axis."""
        return tuple(int(s) for s in self.occupied.shape)  # type: ignore[return-value]

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """World-space (min corner, max corner) of the grid box."""
        return self.origin.copy(), self.origin + np.asarray(self.shape) * self.voxel_size

    def world_to_voxel(self, xyz: np.ndarray) -> np.ndarray:
        """Float voxel indices of world points (..., 3); integer values are voxel centres."""
        return (np.asarray(xyz, dtype=np.float64) - self.origin) / self.voxel_size - 0.5

    def voxel_to_world(self, ijk: np.ndarray) -> np.ndarray:
        """World positions of (float or integer) voxel indices (..., 3); integers give voxel centres."""
        return self.origin + (np.asarray(ijk, dtype=np.float64) + 0.5) * self.voxel_size

    def voxel_index(self, xyz: np.ndarray) -> np.ndarray:
        """Integer index (..., 3) of the voxel containing each world point, clipped to the grid."""
        idx = np.floor((np.asarray(xyz, dtype=np.float64) - self.origin) / self.voxel_size).astype(np.int64)
        return np.clip(idx, 0, np.asarray(self.shape) - 1)

    def contains(self, xyz: np.ndarray) -> np.ndarray | bool:
        """Whether world points (..., 3) lie inside the grid box (NaN is outside)."""
        rel = (np.asarray(xyz, dtype=np.float64) - self.origin) / self.voxel_size
        inside = np.all((rel >= 0) & (rel < np.asarray(self.shape)), axis=-1)
        return bool(inside) if np.ndim(inside) == 0 else inside

    def dilate(self, radius_vox: float) -> OccupancyGrid:
        """A copy with every occupied voxel grown into a ball of `radius_vox` voxels (Euclidean)."""
        from md3d.planning.sdf import distance_to_occupied

        radius = float(radius_vox)
        if not np.isfinite(radius) or radius < 0:
            raise InputError(f"radius_vox: expected a number >= 0, got {radius_vox!r}")
        if radius == 0 or not self.occupied.any():
            grown = self.occupied.copy()
        else:
            grown = distance_to_occupied(self.occupied) <= radius
        return OccupancyGrid(grown, self.origin.copy(), self.voxel_size, dict(self.extras))

    @classmethod
    def from_points(
        cls,
        points: np.ndarray,
        shape: tuple[int, int, int] | int = (64, 64, 64),
        bounds: tuple[np.ndarray, np.ndarray] | None = None,
        margin: float = 0.1,
        percentile: tuple[float, float] = (1.0, 99.0),
    ) -> OccupancyGrid:
        """Voxelise a point cloud (N, 3) or point map (H, W, 3); non-finite points are ignored.

        Without `bounds` the box spans the per-axis `percentile` range of the points, grown by `margin`
        (a fraction of that range) on every side; with `bounds=(lo, hi)` it starts at `lo` and covers `hi`.
        Voxels are cubic: the voxel size is the largest extent divided by the voxels along that axis.
        Points outside the box are dropped.
        """
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim < 2 or pts.shape[-1] != 3:
            raise InputError(f"points: expected an array (..., 3), got shape {pts.shape}")
        pts = pts.reshape(-1, 3)
        pts = pts[np.isfinite(pts).all(axis=1)]
        dims = np.asarray((shape,) * 3 if np.isscalar(shape) else shape, dtype=np.int64).reshape(-1)
        if dims.shape != (3,) or (dims < 1).any():
            raise InputError(f"shape: expected 3 positive voxel counts, got {shape!r}")
        if bounds is None:
            if len(pts) == 0:
                raise InputError("points: no finite points to voxelise and no bounds given")
            lo_p, hi_p = float(percentile[0]), float(percentile[1])
            if not 0 <= lo_p < hi_p <= 100:
                raise InputError(f"percentile: expected (low, high) with 0 <= low < high <= 100, got {percentile!r}")
            if not np.isfinite(margin) or margin < 0:
                raise InputError(f"margin: expected a fraction >= 0, got {margin!r}")
            lo = np.percentile(pts, lo_p, axis=0)
            hi = np.percentile(pts, hi_p, axis=0)
            extent = np.maximum(hi - lo, 1e-6)
            lo, hi = lo - margin * extent, hi + margin * extent
        else:
            try:
                lo = np.asarray(bounds[0], dtype=np.float64).reshape(3)
                hi = np.asarray(bounds[1], dtype=np.float64).reshape(3)
            except (TypeError, ValueError, IndexError) as exc:
                raise InputError(f"bounds: expected (min xyz, max xyz), got {bounds!r}") from exc
            if not (np.isfinite(lo).all() and np.isfinite(hi).all() and (hi > lo).all()):
                raise InputError(f"bounds: expected finite min < max on every axis, got {bounds!r}")
        voxel_size = float(np.max((hi - lo) / dims))
        occupied = np.zeros(tuple(dims), dtype=bool)
        idx = np.floor((pts - lo) / voxel_size).astype(np.int64)
        keep = np.all((idx >= 0) & (idx < dims), axis=1)
        idx = idx[keep]
        occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True
        return cls(occupied, lo, voxel_size)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the grid (and its extras) to a compressed `.npz`, atomically."""
        arrays = {"occupied": self.occupied, "origin": self.origin, "voxel_size": np.float64(self.voxel_size)}
        arrays.update(self.extras)
        return write_npz_atomic(path, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> OccupancyGrid:
        """Read a grid written by `save` (extra arrays come back in `extras`)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(2, "No such file", str(path))
        try:
            with np.load(path, allow_pickle=False) as data:
                missing = [k for k in _RESERVED_KEYS if k not in data.files]
                if missing:
                    raise InputError(f"{path}: not an occupancy grid, missing arrays {missing}")
                extras = {k: data[k] for k in data.files if k not in _RESERVED_KEYS}
                return cls(data["occupied"], data["origin"], float(data["voxel_size"]), extras)
        except InputError:
            raise
        except (OSError, ValueError) as exc:
            raise InputError(f"{path}: unreadable occupancy grid ({exc})") from exc
