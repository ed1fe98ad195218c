"""Procedural planning scenes (tabletop with a wall, cluttered boxes) for the demo, tests and benchmark."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from md3d.planning.grid import OccupancyGrid


@dataclass(eq=False)
class PlanningScene:
    """A grid with the manipulated object's voxels and the planner's three key points (world, z up)."""

    grid: OccupancyGrid
    object_voxels: np.ndarray
    start: np.ndarray
    grasp: np.ndarray
    place: np.ndarray


def _box(occ: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    lo = np.clip(np.asarray(lo, dtype=np.int64), 0, occ.shape)
    hi = np.clip(np.asarray(hi, dtype=np.int64), 0, occ.shape)
    occ[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] = True


def tabletop_scene(n: int = 64, seed: int = 0, extent: float = 0.8) -> PlanningScene:
    """A table slab, a box-shaped object on it, and a wall between the object and the place point.

    The grid is n^3 voxels over an `extent` metre cube (z up, table at the bottom); the seed jitters the
    object, wall and gripper start.
    """
    rng = np.random.default_rng(seed)
    vs = extent / n
    occ = np.zeros((n, n, n), dtype=bool)
    table = max(2, round(0.12 * n))
    _box(occ, (0, 0, 0), (n, n, table))
    half = max(2, round(0.05 * n))
    ox = round(0.25 * n + rng.integers(-2, 3) * n / 64)
    oy = round(0.5 * n + rng.integers(-4, 5) * n / 64)
    obj = np.zeros_like(occ)
    _box(obj, (ox - half, oy - half, table), (ox + half, oy + half, table + 2 * half))
    wx = round(0.5 * n + rng.integers(-2, 3) * n / 64)
    wall_h = round((0.5 + 0.1 * rng.random()) * n)
    _box(occ, (wx - max(1, n // 32), round(0.1 * n), table), (wx + max(1, n // 32), round(0.9 * n), wall_h))
    occ |= obj
    grid = OccupancyGrid(occ, np.array([-extent / 2, -extent / 2, 0.0]), vs)
    centre_z = table + half - 0.5
    grasp = grid.voxel_to_world(np.array([ox - 0.5, oy - 0.5, centre_z]))
    place = grid.voxel_to_world(np.array([round(0.78 * n), round(0.5 * n), centre_z]))
    start = grid.voxel_to_world(np.array([0.15 * n + rng.random() * 0.1 * n, 0.15 * n, 0.8 * n]))
    return PlanningScene(grid, obj, start, grasp, place)


def cluttered_scene(n: int = 64, seed: int = 0, occupancy: float = 0.2, extent: float = 1.0) -> PlanningScene:
    """Random axis-aligned boxes filling about `occupancy` of the volume, plus a wall across the middle.

    Boxes are large (sides n/10 to n/5) so that, at 20% occupancy, free space with the default 2-voxel
    clearance still percolates; a sphere around each key point is kept free so the endpoints are usable,
    and the wall leaves the top fifth open. No corridor is carved: paths weave between the boxes.
    """
    rng = np.random.default_rng(seed)
    occ = np.zeros((n, n, n), dtype=bool)
    wx = n // 2
    _box(occ, (wx - max(1, n // 32), 0, 0), (wx + max(1, n // 32), n, round(0.8 * n)))
    keys = np.array([[0.1 * n, 0.1 * n, 0.5 * n], [0.2 * n, 0.85 * n, 0.3 * n], [0.85 * n, 0.2 * n, 0.3 * n]])
    ii, jj, kk = np.indices(occ.shape, sparse=True)
    keep_free = np.zeros_like(occ)
    for c in keys:
        keep_free |= (ii - c[0]) ** 2 + (jj - c[1]) ** 2 + (kk - c[2]) ** 2 <= (0.08 * n) ** 2
    lo_side, hi_side = max(2, n // 10), max(3, n // 5)
    while (occ & ~keep_free).mean() < occupancy:
        side = rng.integers(lo_side, hi_side + 1, size=3)
        corner = rng.integers(0, n - side + 1)
        _box(occ, corner, corner + side)
    occ &= ~keep_free
    grid = OccupancyGrid(occ, np.full(3, -extent / 2), extent / n)
    start, grasp, place = (grid.voxel_to_world(c) for c in keys)
    return PlanningScene(grid, np.zeros_like(occ), start, grasp, place)
