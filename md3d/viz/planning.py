"""Planning figures: the occupancy with the A* and optimised paths in 3D, and per-frame speed plots."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from md3d.utils.atomic import atomic_path

STAGE_NAMES = ("approach", "manipulate", "return")
STAGE_COLORS = ("tab:blue", "tab:orange", "tab:green")
MAX_SIDE = 32  # voxels per axis drawn; larger grids are max-pooled
UP_AXES = ("x", "y", "z", "-x", "-y", "-z")


def _display(up: str) -> tuple[Any, np.ndarray, list[str]]:
    """(world points -> plot x, y, z; each world axis's plot-z share (for shading); axis labels) for an `up`
    axis name: the other two axes as they are, the vertical one times its sign (labelled as what it shows)."""
    if up not in UP_AXES:
        raise ValueError(f"up: expected one of {UP_AXES}, got {up!r}")
    a = "xyz".index(up[-1])
    rest = [d for d in range(3) if d != a]
    order, sign = [rest[0], rest[1], a], (-1.0 if up.startswith("-") else 1.0)
    labels = ["xyz"[rest[0]], "xyz"[rest[1]], f"height (= {up})" if sign < 0 else f"{up} (up)"]
    return (lambda xyz: _to_display(xyz, order, sign)), np.eye(3)[a], labels


def _figure(size: tuple[float, float]) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=110)
    FigureCanvasAgg(fig)  # Agg, no pyplot state: safe in scripts, tests and worker threads
    return fig


def _save(fig: Any, path: str | os.PathLike) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    return Path(path)


def _pooled(mask: np.ndarray, max_side: int) -> tuple[np.ndarray, int]:
    """Max-pool a boolean grid by the smallest integer factor that brings every side to <= max_side."""
    factor = max(1, int(np.ceil(max(mask.shape) / max_side)))
    if factor == 1:
        return mask, 1
    pad = [(0, (-n) % factor) for n in mask.shape]
    m = np.pad(mask, pad)
    sx, sy, sz = (n // factor for n in m.shape)
    return m.reshape(sx, factor, sy, factor, sz, factor).any(axis=(1, 3, 5)), factor


def _exposed_faces(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corners (F, 4, 3), in voxel-edge units, and normal axis (F,) of every face bordering free space."""
    padded = np.pad(mask, 1)
    quads, normals = [], []
    for axis in range(3):
        u, v = [d for d in range(3) if d != axis]
        for side in (0, 1):
            neighbour = np.roll(padded, -1 if side else 1, axis=axis)[1:-1, 1:-1, 1:-1]
            cells = np.argwhere(mask & ~neighbour).astype(np.float64)
            if not len(cells):
                continue
            base = cells.copy()
            base[:, axis] += side
            corners = np.repeat(base[:, None], 4, axis=1)
            corners[:, 1, u] += 1
            corners[:, 2, u] += 1
            corners[:, 2, v] += 1
            corners[:, 3, v] += 1
            quads.append(corners)
            normals.append(np.full(len(cells), axis))
    if not quads:
        return np.zeros((0, 4, 3)), np.zeros(0, dtype=int)
    return np.concatenate(quads), np.concatenate(normals)


def _to_display(xyz: np.ndarray, order: list[int], sign: float) -> np.ndarray:
    """World points (..., 3) in plot axes: the `order` axes, the last (vertical) one times `sign`."""
    out = np.asarray(xyz, dtype=np.float64)[..., order]
    out[..., 2] *= sign
    return out


def _draw_voxels(
    ax: Any, grid: Any, mask: np.ndarray, color: str, alpha: float, view: Any, up: np.ndarray
) -> None:
    """Draw `mask` as translucent boxes (one polygon collection of exposed faces), pooled to MAX_SIDE;
    `view` maps world points to plot axes, `up` (3,) is how vertical each grid axis is drawn."""
    from matplotlib.colors import to_rgb
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    pooled, factor = _pooled(mask, MAX_SIDE)
    faces, normals = _exposed_faces(pooled)
    if not len(faces):
        return
    world = view(grid.origin + faces * factor * grid.voxel_size)
    shade = (0.65 + 0.35 * np.abs(np.asarray(up, dtype=np.float64)))[normals]  # fixed light: tops bright, sides darker
    colors = np.concatenate([np.asarray(to_rgb(color))[None] * shade[:, None], np.full((len(shade), 1), alpha)], 1)
    ax.add_collection3d(Poly3DCollection(world, facecolors=colors, edgecolors="none"))


def plot_motion_3d(
    path: str | os.PathLike,
    grid: Any,
    gripper_xyz: np.ndarray,
    object_xyz: np.ndarray | None = None,
    plan: Any = None,
    object_voxels: np.ndarray | None = None,
    title: str | None = None,
    up: str = "-y",
    frame: Any = None,
) -> Path:
    """plan_3d.png: the occupancy (max-pooled voxels), the three A* paths (dashed) and optimised paths (solid).

    Without a `plan` (e.g. a given trajectory) the gripper (and object) tracks are drawn instead. `frame`
    (md3d.viz.table.TableFrame) draws it in the table's frame (height above the table up); without one `up`
    is the world axis drawn vertically: "-y" for camera coordinates (the default), "z" for z-up worlds.
    """
    if frame is not None:
        from md3d.viz.table import AXIS_LABELS

        view, vertical, labels = frame.to_table, np.abs(frame.up), list(AXIS_LABELS)
    else:
        view, vertical, labels = _display(up)

    fig = _figure((7.5, 6.5))
    ax = fig.add_subplot(projection="3d")
    occupied = np.asarray(grid.occupied, dtype=bool)
    obj = None if object_voxels is None else np.asarray(object_voxels, dtype=bool)
    scene = occupied & ~obj if obj is not None and obj.shape == occupied.shape else occupied
    _draw_voxels(ax, grid, scene, "0.75", 0.25, view, vertical)
    if obj is not None and obj.shape == occupied.shape and obj.any():
        _draw_voxels(ax, grid, obj, "tab:red", 0.35, view, vertical)
    if plan is not None:
        for k, (initial, optimised) in enumerate(zip(plan.initial_paths, plan.optimized_paths, strict=True)):
            color = STAGE_COLORS[k % 3]
            ax.plot(*view(initial).T, ls="--", lw=1.2, c=color, alpha=0.8)
            ax.plot(*view(optimised).T, ls="-", lw=2.2, c=color, label=f"{STAGE_NAMES[k % 3]}")
        ax.plot([], [], ls="--", c="k", label="A* (initial)")
        ax.plot([], [], ls="-", c="k", label="optimised")
    else:
        ax.plot(*view(gripper_xyz).T, "-", lw=2, c="tab:blue", label="gripper")
    if object_xyz is not None:
        ax.plot(*view(object_xyz).T, ":", lw=1.5, c="tab:red", label="object centre")
    ax.scatter(*view(gripper_xyz)[0], s=40, c="k", marker="o", label="start")
    lo3, hi3 = (np.asarray(c, dtype=np.float64) for c in grid.bounds)
    corners = view(np.array([[(hi3 if i >> k & 1 else lo3)[k] for k in range(3)] for i in range(8)]))
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_zlabel(labels[2])
    ax.legend(loc="upper left", fontsize=7, framealpha=0.7)
    if frame is not None or up == "-y":  # look roughly the way the camera does
        ax.view_init(elev=20 if frame is None else 25, azim=-80 if frame is None else -65)
    else:
        ax.view_init(elev=25, azim=-60)
    ax.set_title(title or "occupancy and planned paths")
    return _save(fig, path)


def plot_speeds(path: str | os.PathLike, gripper_xyz: np.ndarray, plan: Any = None, title: str | None = None) -> Path:
    """velocity.png: per-frame gripper speed before and after time reallocation (the paper's figure).

    Without a `plan` only the speed of `gripper_xyz` is drawn.
    """
    fig = _figure((8.0, 3.6))
    ax = fig.add_subplot()
    g = np.asarray(gripper_xyz, dtype=np.float64)
    frames = np.arange(len(g))
    if plan is not None:
        ax.plot(frames, plan.speeds_before, "o--", ms=3, c="0.45", label="before reallocation")
        ax.plot(frames, plan.speeds_after, "o-", ms=3, c="tab:blue", label="after reallocation")
        stage = np.asarray(plan.stage)
        for k in range(int(stage.max()) + 1):
            sel = frames[stage == k]
            if len(sel):
                ax.axvspan(sel[0] - 0.5, sel[-1] + 0.5, color=STAGE_COLORS[k % 3], alpha=0.08)
                ax.text(sel.mean(), 0.98, STAGE_NAMES[k % 3], transform=ax.get_xaxis_transform(),
                        ha="center", va="top", fontsize=8)
    else:
        speed = np.zeros(len(g))
        speed[1:] = np.linalg.norm(np.diff(g, axis=0), axis=1)
        ax.plot(frames, speed, "o-", ms=3, c="tab:blue", label="gripper speed")
    ax.set_xlabel("frame")
    ax.set_ylabel("speed (units / frame)")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, frameon=False)
    ax.set_title(title or "gripper speed per frame")
    return _save(fig, path)
