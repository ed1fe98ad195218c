"""A* against an independent shortest-path computation (scipy's Dijkstra) on a maze."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from md3d.planning import OccupancyGrid, PlannerConfig, plan_pick_and_place
from md3d.planning.astar import astar
from md3d.planning.polyline import path_length


def maze() -> np.ndarray:
    """A serpentine maze: three walls with gaps at alternating ends (corridors 5-6 voxels wide, 40 long)."""
    occ = np.zeros((28, 48, 5), dtype=bool)
    occ[6:8, :41] = True
    occ[13:15, 7:] = True
    occ[20:22, :41] = True
    return occ


def geodesic(traversable: np.ndarray, start, goal) -> float:
    """Shortest 26-connected Euclidean-cost distance with scipy's Dijkstra over the traversable voxels."""
    cells = np.argwhere(traversable)
    index = -np.ones(traversable.shape, dtype=np.int64)
    index[tuple(cells.T)] = np.arange(len(cells))
    rows, cols, weights = [], [], []
    for d in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij")).reshape(3, -1).T:
        if not d.any():
            continue
        nb = cells + d
        ok = np.all((nb >= 0) & (nb < traversable.shape), axis=1)
        ok[ok] = traversable[tuple(nb[ok].T)]
        rows.append(index[tuple(cells[ok].T)])
        cols.append(index[tuple(nb[ok].T)])
        weights.append(np.full(ok.sum(), np.linalg.norm(d)))
    n = len(cells)
    graph = coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    dist = dijkstra(graph.tocsr(), indices=index[tuple(start)])
    return float(dist[index[tuple(goal)]])


def test_astar_is_optimal_on_the_maze():
    trav = ndimage.distance_transform_edt(~maze()) > 1.0
    start, goal = (2, 2, 2), (25, 2, 2)
    path = astar(trav, start, goal)
    assert path is not None and tuple(path[0]) == start and tuple(path[-1]) == goal
    steps = np.abs(np.diff(path, axis=0))
    assert steps.max() == 1 and (steps.sum(axis=1) > 0).all()
    assert trav[tuple(path.T)].all()
    expected = geodesic(trav, start, goal)
    assert path_length(path) == pytest.approx(expected, rel=1e-6)
    assert path_length(astar(trav, start, goal, heuristic="octile")) == pytest.approx(expected, rel=1e-6)


def test_astar_unreachable_returns_none():
    trav = np.ones((9, 9, 9), dtype=bool)
    trav[3:6, 3:6, 3:6] = False
    trav[4, 4, 4] = True
    assert astar(trav, (0, 0, 0), (4, 4, 4)) is None


def test_planned_maze_path_is_near_the_geodesic(occupied_hits):
    occ = maze()
    grid = OccupancyGrid(occ, np.zeros(3), 1.0)
    cfg = PlannerConfig.shipped(clearance_vox=1.5, safe_distance_vox=1.5)
    start, goal = grid.voxel_to_world([2, 2, 2]), grid.voxel_to_world([25, 2, 2])
    plan = plan_pick_and_place(grid, start, goal, grid.voxel_to_world([25, 40, 2]), config=cfg)
    trav = ndimage.distance_transform_edt(~occ) > 1.5
    optimal = geodesic(trav, (2, 2, 2), (25, 2, 2))
    assert path_length(plan.initial_paths[0]) == pytest.approx(optimal, rel=1e-5)
    assert abs(path_length(plan.optimized_paths[0]) / optimal - 1) <= 0.10
    for path in plan.optimized_paths:
        assert occupied_hits(grid, occ, path) == 0
