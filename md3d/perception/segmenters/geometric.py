"""Weight-free segmentation: the connected 3D component above the support plane that holds the click."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from md3d.errors import InputError, PerceptionError
from md3d.perception.plane import Plane
from md3d.perception.pointmap import PointMap
from md3d.utils.typed import preset_settings


@dataclass(frozen=True)
class GeometricSettings:
    """Every setting of `segmenter=geometric` (conf/segmenter/geometric.yaml, where each is documented and
    valued; no value is written here)."""

    cell_size: float  # connectivity cell, in grid voxels
    min_height: float  # cells: points closer to the table are the table
    click_radius: int  # pixels searched around the click
    close_holes: bool
    background_share: float  # other planes this large relative to the support are background

    def __post_init__(self) -> None:
        for key in ("cell_size", "min_height", "background_share"):
            object.__setattr__(self, key, _number(key, getattr(self, key), positive=key == "cell_size"))
        if isinstance(self.click_radius, bool) or not isinstance(self.click_radius, int) or self.click_radius < 0:
            raise InputError(f"segmenter.click_radius: expected an integer >= 0, got {self.click_radius!r}")
        if not isinstance(self.close_holes, bool):
            raise InputError(f"segmenter.close_holes: expected true or false, got {self.close_holes!r}")


def _number(key: str, value: Any, positive: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (value > 0 if positive else value >= 0):
        raise InputError(f"segmenter.{key}: expected a number {'> 0' if positive else '>= 0'}, got {value!r}")
    return float(value)


class GeometricSegmenter:
    """`segmenter=geometric`: 26-connected cells of points above the table, projected back to a mask.

    Sizes are in cells of `cell_size` grid voxels, so the segmenter behaves the same at any scene scale.
    Points on other dominant planes at least `background_share` as large as the support (a wall or panel
    the object leans against) are background too, so objects touching them stay separate.
    """

    def __init__(self, settings: GeometricSettings | None = None, **changes: Any) -> None:
        """`settings` (default: conf/segmenter/geometric.yaml's) with `changes` laid over them; Hydra's
        `_target_` instantiation passes every key of the YAML as a change."""
        self.settings: GeometricSettings = preset_settings(GeometricSettings, "segmenter", "geometric",
                                                           settings, changes)

    def __call__(
        self,
        image: np.ndarray,
        click: tuple[float, float],
        *,
        pointmap: PointMap,
        valid: np.ndarray,
        plane: Plane,
        voxel_size: float,
        box: tuple[float, float, float, float] | None = None,
        planes: list[Plane] | None = None,
        points: Sequence[tuple[float, float, int]] | None = None,
    ) -> np.ndarray:
        """Mask (H, W) of the component under `click`; PerceptionError if the click is on the plane."""
        if points:
            raise InputError("object_points: segmenter=geometric takes one click; use segmenter=convexity or sam")
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components
        from scipy.spatial import cKDTree

        cell = self.settings.cell_size * voxel_size
        height = plane.distance(pointmap.points)
        region = height > self.settings.min_height * cell
        for other in planes or ():
            if other is not plane and other.inliers >= self.settings.background_share * plane.inliers:
                region &= np.abs(other.distance(pointmap.points)) > self.settings.min_height * cell
        if box is not None:
            region &= _box_mask(box, region.shape)
        above = valid & region
        seed = _seed_pixel(above, click, self.settings.click_radius)
        if seed is None:
            raise PerceptionError(
                f"segmenter: nothing above the support plane at click ({click[0]:g}, {click[1]:g}); "
                "click on an object standing on the table"
            )
        flat = pointmap.points.reshape(-1, 3)
        pix = np.flatnonzero(above)
        keys = np.floor(flat[pix] / cell).astype(np.int64)
        lo = keys.min(axis=0)
        span = keys.max(axis=0) - lo + 3
        cells, cell_of_pix = np.unique(_linear(keys, lo, span), return_inverse=True)
        cell_of_pix = cell_of_pix.reshape(-1)
        ijk = np.stack(np.unravel_index(cells, tuple(span)), axis=1)
        pairs = cKDTree(ijk).query_pairs(r=np.sqrt(3.0) + 1e-6, output_type="ndarray")
        n = len(cells)
        graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        _, labels = connected_components(graph, directed=False)
        in_object = labels == labels[cell_of_pix[np.searchsorted(pix, seed)]]
        mask = np.zeros(above.size, dtype=bool)
        mask[pix[in_object[cell_of_pix]]] = True
        # Edge pixels the flying-pixel filter dropped still belong to the object if their point lies in
        # one of its cells (otherwise the mask would lose its rim).
        rim = np.flatnonzero((pointmap.valid & ~valid & region).reshape(-1))
        if len(rim):
            rkeys = np.floor(flat[rim] / cell).astype(np.int64)
            ok = np.all((rkeys >= lo) & (rkeys < lo + span), axis=1)
            rim, rlin = rim[ok], _linear(rkeys[ok], lo, span)
            at = np.clip(np.searchsorted(cells, rlin), 0, n - 1)
            hit = (cells[at] == rlin) & in_object[at]
            mask[rim[hit]] = True
        mask = mask.reshape(above.shape)
        return _close(mask) if self.settings.close_holes else mask


def _linear(keys: np.ndarray, lo: np.ndarray, span: np.ndarray) -> np.ndarray:
    """Row-major linear index of integer cells `keys` (N, 3) in a box starting at `lo` of size `span`."""
    k = keys - lo
    return (k[:, 0] * span[1] + k[:, 1]) * span[2] + k[:, 2]


def _box_mask(box: tuple[float, float, float, float], shape: tuple[int, int]) -> np.ndarray:
    u0, v0, u1, v1 = (int(round(b)) for b in box)
    m = np.zeros(shape, dtype=bool)
    m[max(v0, 0) : max(v1 + 1, 0), max(u0, 0) : max(u1 + 1, 0)] = True
    return m


def _seed_pixel(candidates: np.ndarray, click: tuple[float, float], radius: int) -> int | None:
    """Flat index of the candidate pixel nearest the click within `radius` pixels, or None."""
    h, w = candidates.shape
    u, v = int(round(click[0])), int(round(click[1]))
    v0, v1, u0, u1 = max(v - radius, 0), min(v + radius + 1, h), max(u - radius, 0), min(u + radius + 1, w)
    vv, uu = np.nonzero(candidates[v0:v1, u0:u1])
    if len(vv) == 0:
        return None
    d2 = (vv + v0 - v) ** 2 + (uu + u0 - u) ** 2
    i = int(np.argmin(d2))
    return int((vv[i] + v0) * w + uu[i] + u0)


def _close(mask: np.ndarray) -> np.ndarray:
    """Fill pinholes (pixels without depth, removed edge pixels) inside the mask."""
    from scipy.ndimage import binary_closing, binary_fill_holes

    return binary_fill_holes(binary_closing(mask, structure=np.ones((3, 3), bool), iterations=2)) | mask
