"""A* search on a voxel grid: 26-connected, Euclidean step cost and heuristic, compiled with numba."""

from __future__ import annotations

import numba as nb
import numpy as np

from md3d.errors import InputError
from md3d.planning.config import HEURISTICS
from md3d.utils.typed import require_one_of

# A heuristic a hair above the admissible one breaks ties toward deeper nodes (far fewer expansions on
# open ground); the path stays within 1e-6 (relative) of the optimum.
_TIE_BREAK = 1.0 + 1e-6
_SQRT2 = float(np.sqrt(2.0))
_SQRT3 = float(np.sqrt(3.0))


@nb.njit(cache=True)
def _pack(key: float, node: int) -> np.int64:
    """One sortable int64 per heap entry: the key >= 0 in fixed point (2^-16 voxel) above a 32-bit node."""
    fixed = min(np.int64(key * 65536.0), np.int64(0x7FFFFFFF))
    return (fixed << 32) | np.int64(node)


@nb.njit(cache=True)
def _heap_push(heap: np.ndarray, size: int, item: np.int64) -> int:
    """Insert into a 4-ary min-heap (shallower than binary: fewer cache misses per pop)."""
    i = size
    while i > 0:
        parent = (i - 1) >> 2
        if heap[parent] <= item:
            break
        heap[i] = heap[parent]
        i = parent
    heap[i] = item
    return size + 1


@nb.njit(cache=True)
def _heap_pop(heap: np.ndarray, size: int) -> int:
    """Remove the root (the caller has read heap[0]); return the new size."""
    size -= 1
    item = heap[size]
    i = 0
    while True:
        first = 4 * i + 1
        if first >= size:
            break
        child = first
        best = heap[first]
        for c in range(first + 1, min(first + 4, size)):
            if heap[c] < best:
                best = heap[c]
                child = c
        if best >= item:
            break
        heap[i] = heap[child]
        i = child
    if size > 0:
        heap[i] = item
    return size


@nb.njit(cache=True)
def _heuristic(di: int, dj: int, dk: int, octile: bool) -> float:
    """Euclidean distance, or (octile) the exact 26-connected distance on an empty grid; both admissible."""
    a = abs(di)
    b = abs(dj)
    c = abs(dk)
    if not octile:
        return np.sqrt(float(a * a + b * b + c * c))
    lo = min(a, b, c)
    hi = max(a, b, c)
    mid = a + b + c - lo - hi
    return _SQRT3 * lo + _SQRT2 * (mid - lo) + (hi - mid)


@nb.njit(cache=True)
def _astar(
    traversable: np.ndarray, start: np.ndarray, goal: np.ndarray, octile: bool
) -> tuple[np.ndarray, int]:
    """Shortest 26-connected path of voxel indices (M, 3) from start to goal; empty if unreachable.

    The start is expanded even if not traversable; the goal must be traversable to be reached.
    Returns (path, number of expanded nodes).
    """
    nx, ny, nz = traversable.shape
    # a one-voxel blocked border turns neighbour lookup into a flat offset with no bounds checks
    py, pz = ny + 2, nz + 2
    padded = np.zeros((nx + 2) * py * pz, dtype=np.bool_)
    for i in range(nx):
        for j in range(ny):
            base = ((i + 1) * py + (j + 1)) * pz + 1
            for k in range(nz):
                padded[base + k] = traversable[i, j, k]
    total = padded.shape[0]
    s = ((start[0] + 1) * py + start[1] + 1) * pz + start[2] + 1
    t = ((goal[0] + 1) * py + goal[1] + 1) * pz + goal[2] + 1
    if s == t:
        return start.reshape(1, 3).copy(), 0
    g = np.full(total, np.inf)
    parent = np.empty(total, dtype=np.int32)  # only read along the found path
    closed = np.zeros(total, dtype=np.bool_)
    offs = np.empty((26, 3), dtype=np.int64)
    flat_off = np.empty(26, dtype=np.int64)
    cost = np.empty(26, dtype=np.float64)
    m = 0
    for di in range(-1, 2):
        for dj in range(-1, 2):
            for dk in range(-1, 2):
                if di == 0 and dj == 0 and dk == 0:
                    continue
                offs[m, 0] = di
                offs[m, 1] = dj
                offs[m, 2] = dk
                flat_off[m] = (di * py + dj) * pz + dk
                cost[m] = np.sqrt(di * di + dj * dj + dk * dk)
                m += 1
    cap = 4096
    heap = np.empty(cap, dtype=np.int64)
    low = np.int64(0xFFFFFFFF)
    gi, gj, gk = goal[0] + 1, goal[1] + 1, goal[2] + 1
    g[s] = 0.0
    h0 = _heuristic(start[0] - goal[0], start[1] - goal[1], start[2] - goal[2], octile)
    size = _heap_push(heap, 0, _pack(h0 * _TIE_BREAK, s))
    expanded = 0
    found = False
    while size > 0:
        u = heap[0] & low
        size = _heap_pop(heap, size)
        if closed[u]:
            continue
        closed[u] = True
        expanded += 1
        if u == t:
            found = True
            break
        ui = u // (py * pz)
        uj = (u // pz) % py
        uk = u % pz
        gu = g[u]
        for m in range(26):
            v = u + flat_off[m]
            if not padded[v] or closed[v]:
                continue
            gv = gu + cost[m]
            if gv < g[v]:
                g[v] = gv
                parent[v] = u
                di = ui + offs[m, 0] - gi
                dj = uj + offs[m, 1] - gj
                dk = uk + offs[m, 2] - gk
                h = _heuristic(di, dj, dk, octile)
                if size == cap:
                    cap *= 2
                    grown = np.empty(cap, dtype=np.int64)
                    grown[:size] = heap[:size]
                    heap = grown
                size = _heap_push(heap, size, _pack(gv + h * _TIE_BREAK, v))
    if not found:
        return np.empty((0, 3), dtype=np.int64), expanded
    count = 1
    u = t
    while u != s:
        u = parent[u]
        count += 1
    path = np.empty((count, 3), dtype=np.int64)
    u = t
    for n in range(count - 1, -1, -1):
        path[n, 0] = u // (py * pz) - 1
        path[n, 1] = (u // pz) % py - 1
        path[n, 2] = u % pz - 1
        if n > 0:
            u = parent[u]
    return path, expanded




def astar(
    traversable: np.ndarray, start: np.ndarray, goal: np.ndarray, heuristic: str = "euclidean"
) -> np.ndarray | None:
    """Shortest 26-connected voxel path (M, 3) int64 from `start` to `goal` over `traversable`, or None.

    Steps cost their Euclidean length (1, sqrt 2, sqrt 3); the heuristic is the Euclidean distance to the
    goal, or `octile`, the 26-connected distance on an empty grid (tighter, same optimal paths, fewer
    expansions in clutter).
    Inflate obstacles before calling (e.g. `traversable = sdf > clearance`): with a clearance >= 1 voxel
    every straight step then runs through free voxels only.
    """
    require_one_of("heuristic", heuristic, HEURISTICS)
    trav = np.ascontiguousarray(traversable, dtype=bool)
    if trav.ndim != 3:
        raise InputError(f"traversable: expected a 3D boolean grid, got shape {trav.shape}")
    s = np.asarray(start, dtype=np.int64).reshape(3)
    t = np.asarray(goal, dtype=np.int64).reshape(3)
    for name, p in (("start", s), ("goal", t)):
        if (p < 0).any() or (p >= trav.shape).any():
            raise InputError(f"{name}: voxel {p.tolist()} is outside the grid {trav.shape}")
    if np.prod(np.add(trav.shape, 2)) >= 2**31:
        raise InputError(f"traversable: grid {trav.shape} is too large for the planner (under 2^31 voxels)")
    if not trav[tuple(t)]:
        return None
    path, _ = _astar(trav, s, t, heuristic == "octile")
    return path if len(path) else None

