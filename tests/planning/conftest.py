"""Shared planning fixtures: procedural scenes and an independent dense collision check."""

from __future__ import annotations

import numpy as np
import pytest

from md3d.planning import OccupancyGrid, plan_pick_and_place
from md3d.planning.scenes import tabletop_scene


def dense_points(path: np.ndarray, step: float) -> np.ndarray:
    """Points every `step` (path units) along each segment of a polyline, endpoints included."""
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(out)


def _occupied_hits(grid: OccupancyGrid, blocked: np.ndarray, path_world: np.ndarray) -> int:
    pts = dense_points(np.asarray(path_world, dtype=np.float64), 0.05 * grid.voxel_size)
    idx = np.floor((pts - grid.origin) / grid.voxel_size).astype(int)
    assert (idx >= 0).all() and (idx < grid.shape).all(), "path leaves the grid"
    return int(blocked[idx[:, 0], idx[:, 1], idx[:, 2]].sum())


@pytest.fixture(scope="session")
def occupied_hits():
    """hits(grid, blocked, path_world): densely sampled points of a world polyline inside `blocked` voxels."""
    return _occupied_hits


@pytest.fixture(scope="session")
def tabletop():
    """The seeded 48^3 tabletop scene (table, object box, wall between object and place point)."""
    return tabletop_scene(48, seed=3)


@pytest.fixture(scope="session")
def tabletop_plan(tabletop):
    """The default (paper) plan of the tabletop scene."""
    s = tabletop
    return plan_pick_and_place(s.grid, s.start, s.grasp, s.place, num_frames=49, object_voxels=s.object_voxels)
