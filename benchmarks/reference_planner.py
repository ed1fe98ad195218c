"""Reference planner for the benchmark and the tests: plain-Python heapq A* and torch-autograd Adam.

It computes the same things as md3d.planning (scipy's EDT for the SDF, the same 26-connected A* with
Euclidean cost and heuristic, the same Eq. 1-5 losses, torch.optim.Adam) the straightforward way, so the
fast path can be checked against it and timed against it.
"""

from __future__ import annotations

import contextlib
import heapq
import math
import time

import numpy as np
import torch
from scipy import ndimage

NEIGHBOURS = [(di, dj, dk) for di in (-1, 0, 1) for dj in (-1, 0, 1) for dk in (-1, 0, 1) if di or dj or dk]


def reference_sdf(occupied: np.ndarray) -> np.ndarray:
    """Signed EDT in voxels (positive in free space) with scipy."""
    return (ndimage.distance_transform_edt(~occupied) - ndimage.distance_transform_edt(occupied)).astype(np.float32)


def reference_astar(traversable: np.ndarray, start, goal) -> list[tuple[int, int, int]] | None:
    """Textbook A* with heapq over a dict of g-scores."""
    start, goal = tuple(int(v) for v in start), tuple(int(v) for v in goal)
    shape = traversable.shape
    g = {start: 0.0}
    parent = {start: None}
    heap = [(math.dist(start, goal), start)]
    closed = set()
    while heap:
        _, u = heapq.heappop(heap)
        if u in closed:
            continue
        if u == goal:
            path = []
            while u is not None:
                path.append(u)
                u = parent[u]
            return path[::-1]
        closed.add(u)
        for d in NEIGHBOURS:
            v = (u[0] + d[0], u[1] + d[1], u[2] + d[2])
            if not (0 <= v[0] < shape[0] and 0 <= v[1] < shape[1] and 0 <= v[2] < shape[2]):
                continue
            if v in closed or not traversable[v]:
                continue
            gv = g[u] + math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
            if gv < g.get(v, math.inf):
                g[v] = gv
                parent[v] = u
                heapq.heappush(heap, (gv + math.dist(v, goal), v))
    return None


def trilinear_torch(sdf: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """Trilinear SDF values at voxel coordinates p (N, 3), clamped to the grid, differentiable in p."""
    size = torch.tensor(sdf.shape, dtype=p.dtype)
    c = torch.minimum(torch.clamp(p, min=0.0), size - 1)
    base = torch.minimum(torch.floor(c), torch.clamp(size - 2, min=0)).long()
    t = c - base
    out = 0.0
    for corner in range(8):
        o = torch.tensor([(corner >> 2) & 1, (corner >> 1) & 1, corner & 1])
        idx = torch.minimum(base + o, (size - 1).long())
        w = torch.prod(torch.where(o.bool(), t, 1 - t), dim=1)
        out = out + w * sdf[idx[:, 0], idx[:, 1], idx[:, 2]]
    return out


def reference_losses(p: torch.Tensor, sdf: torch.Tensor, d_safe: float, eps: float = 1e-6) -> dict[str, torch.Tensor]:
    """Eq. 1-4 written directly in torch (linear hinge collision term)."""
    v = p[1:] - p[:-1]
    a = p[2:] - 2 * p[1:-1] + p[:-2]
    vv = v[:-1]
    cross = torch.linalg.cross(vv, a)
    return {
        "len": (v**2).sum(),
        "acc": 0.5 * (a**2).sum(),
        "cur": 0.5 * ((cross**2).sum(dim=1) / ((vv.norm(dim=1) ** 3) ** 2 + eps)).sum(),
        "col": torch.clamp(d_safe - trilinear_torch(sdf, p), min=0).sum(),
    }


def reference_total(p, sdf, d_safe, w_len, w_acc, w_cur, w_col, eps=1e-6) -> torch.Tensor:
    """Eq. 5."""
    terms = reference_losses(p, sdf, d_safe, eps)
    return w_len * terms["len"] + w_acc * terms["acc"] + w_cur * terms["cur"] + w_col * terms["col"]


def reference_optimize(points: np.ndarray, sdf: np.ndarray, d_safe: float, w_len: float, w_acc: float,
                       w_cur: float, w_col: float, eps: float = 1e-6, iterations: int = 200,
                       lr: float = 0.1) -> np.ndarray:
    """torch.optim.Adam on the interior points, endpoints fixed."""
    field = torch.from_numpy(np.ascontiguousarray(sdf, dtype=np.float32)).double()
    pts = torch.from_numpy(np.asarray(points, dtype=np.float64))
    inner = pts[1:-1].clone().requires_grad_(True)
    opt = torch.optim.Adam([inner], lr=lr)
    for _ in range(iterations):
        opt.zero_grad()
        p = torch.cat([pts[:1], inner, pts[-1:]])
        reference_total(p, field, d_safe, w_len, w_acc, w_cur, w_col, eps).backward()
        opt.step()
    return torch.cat([pts[:1], inner.detach(), pts[-1:]]).numpy()


def _traversable(sdf: np.ndarray, inflate: float, ends: list[np.ndarray]) -> np.ndarray:
    """Voxels farther than `inflate` from obstacles plus the free ball (inflate + 1.5) around each end."""
    trav = sdf > inflate
    ii, jj, kk = np.indices(sdf.shape, sparse=True)
    for e in ends:
        trav |= ((ii - e[0]) ** 2 + (jj - e[1]) ** 2 + (kk - e[2]) ** 2 <= (inflate + 1.5) ** 2) & (sdf > 0)
    return trav


class StageTimer:
    """Accumulates wall-clock and CPU (thread) seconds per stage name."""

    def __init__(self) -> None:
        self.wall: dict[str, float] = {}
        self.cpu: dict[str, float] = {}

    @contextlib.contextmanager
    def __call__(self, stage: str):
        w, c = time.perf_counter(), time.thread_time()
        try:
            yield
        finally:
            self.wall[stage] = self.wall.get(stage, 0.0) + time.perf_counter() - w
            self.cpu[stage] = self.cpu.get(stage, 0.0) + time.thread_time() - c


def reference_plan(grid, start, grasp, place, num_frames, object_voxels, cfg, object_radius_vox) -> dict:
    """The planner's pipeline, stage by stage, with the reference pieces; paths and wall/CPU stage times."""
    from md3d.planning.optimize import num_points
    from md3d.planning.polyline import path_length, resample_polyline
    from md3d.planning.retime import retime
    from md3d.planning.velocity import get_profile

    timer = StageTimer()
    with timer("total"):
        with timer("sdf"):
            blocked = grid.occupied & ~object_voxels if object_voxels is not None else grid.occupied
            sdf = reference_sdf(blocked)
        vox = [grid.world_to_voxel(p) for p in (start, grasp, place)]
        stages = [(vox[0], vox[1], 0.0), (vox[1], vox[2], object_radius_vox), (vox[2], vox[0], 0.0)]
        initial, optimised = [], []
        for a, b, extra in stages:
            with timer("astar"):
                trav = _traversable(sdf, cfg.clearance_vox + extra, [a, b])
                path = reference_astar(trav, np.floor(a + 0.5), np.floor(b + 0.5))
                if path is None:
                    raise RuntimeError("reference A*: no path")
                path = np.asarray(path, dtype=np.float64)
                path[0], path[-1] = a, b
            with timer("optimize"):
                if len(path) <= 2:
                    opt = path.copy()
                else:
                    res = resample_polyline(path, num_points(path_length(path), cfg.points_per_path))
                    opt = reference_optimize(res, sdf, cfg.safe_distance_vox + extra, cfg.w_len, cfg.w_acc,
                                             cfg.w_cur, cfg.w_col, cfg.curvature_eps, cfg.iterations, cfg.lr)
            initial.append(grid.voxel_to_world(path))
            optimised.append(grid.voxel_to_world(opt))
        with timer("retime"):
            retime(optimised, num_frames, get_profile(cfg.velocity, cfg.velocity_ramp))
    return {"initial_paths": initial, "optimized_paths": optimised, "timings": timer.wall, "cpu": timer.cpu}
