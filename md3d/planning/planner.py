"""Three-stage pick-and-place planning: A* per stage, Eq. 1-5 optimisation, then time reallocation."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from md3d.errors import InputError, PlanningError
from md3d.planning.astar import astar
from md3d.planning.config import PlannerConfig, _number, make_config
from md3d.planning.grid import OccupancyGrid
from md3d.planning.optimize import num_points, optimize_path
from md3d.planning.polyline import path_length, resample_polyline
from md3d.planning.retime import MIN_FRAMES_PER_STAGE, retime
from md3d.planning.sdf import compute_sdf
from md3d.planning.velocity import get_profile
from md3d.tracks import PickPlaceTracks
from md3d.utils.atomic import write_npz_atomic

STAGES = ("approach", "manipulate", "return")


@dataclass(eq=False)
class Plan(PickPlaceTracks):
    """A planned pick-and-place: per-frame gripper/object tracks plus the paths and speeds behind them.

    Positions are in the grid's world frame. `stage` is 0 approach, 1 manipulate (gripper closed, object
    carried), 2 return; frame 0 is the start. `initial_paths` are the A* paths, `optimized_paths` the paths
    after optimisation and before time reallocation; `speeds_*` are per-frame speeds (world units / frame).
    """

    initial_paths: list[np.ndarray]
    optimized_paths: list[np.ndarray]
    speeds_before: np.ndarray
    speeds_after: np.ndarray
    adjustments: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the plan to a `.npz` (atomically); `Plan.load` reads it back."""
        arrays: dict[str, np.ndarray] = {
            "gripper_xyz": self.gripper_xyz,
            "object_xyz": self.object_xyz,
            "gripper_closed": self.gripper_closed,
            "stage": self.stage,
            "speeds_before": self.speeds_before,
            "speeds_after": self.speeds_after,
            "adjustments": np.asarray(json.dumps(self.adjustments)),
            "timings": np.asarray(json.dumps(self.timings)),
        }
        for k in range(len(self.initial_paths)):
            arrays[f"initial_path_{k}"] = self.initial_paths[k]
            arrays[f"optimized_path_{k}"] = self.optimized_paths[k]
        return write_npz_atomic(path, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Plan:
        """Read a plan written by `save`."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(2, "No such file", str(path))
        try:
            with np.load(path, allow_pickle=False) as data:
                n = sum(1 for k in data.files if k.startswith("initial_path_"))
                return cls(
                    gripper_xyz=data["gripper_xyz"],
                    object_xyz=data["object_xyz"],
                    gripper_closed=data["gripper_closed"],
                    stage=data["stage"],
                    initial_paths=[data[f"initial_path_{k}"] for k in range(n)],
                    optimized_paths=[data[f"optimized_path_{k}"] for k in range(n)],
                    speeds_before=data["speeds_before"],
                    speeds_after=data["speeds_after"],
                    adjustments=list(json.loads(str(data["adjustments"]))),
                    timings=dict(json.loads(str(data["timings"]))),
                )
        except (KeyError, OSError, ValueError) as exc:
            raise InputError(f"{path}: not a plan file ({exc})") from exc


def _point(value: Any, name: str, grid: OccupancyGrid) -> np.ndarray:
    try:
        xyz = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected 3 numbers (x, y, z), got {value!r}") from exc
    if xyz.shape != (3,):
        raise InputError(f"{name}: expected 3 numbers (x, y, z), got shape {np.shape(value)}")
    if not np.isfinite(xyz).all():
        raise InputError(f"{name}: expected finite coordinates, got {xyz.tolist()}")
    if not grid.contains(xyz):
        lo, hi = grid.bounds
        raise InputError(f"{name}: {xyz.tolist()} is outside the grid box {lo.tolist()} .. {hi.tolist()}")
    return xyz


def _fmt(xyz: np.ndarray) -> str:
    return "(" + ", ".join(f"{c:.4g}" for c in xyz) + ")"


def _nearest_free(sdf: np.ndarray, p_vox: np.ndarray) -> np.ndarray:
    """Centre (voxel coords) of the free voxel nearest to p_vox; -sdf bounds how far it can be."""
    centre = np.clip(np.floor(p_vox + 0.5).astype(np.int64), 0, np.asarray(sdf.shape) - 1)
    r = int(np.ceil(-sdf[tuple(centre)])) + 2
    lo = np.maximum(centre - r, 0)
    hi = np.minimum(centre + r + 1, sdf.shape)
    window = sdf[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
    free = np.argwhere(window > 0) + lo
    if len(free) == 0:
        free = np.argwhere(sdf > 0)
    if len(free) == 0:
        raise PlanningError("planning: the occupancy grid has no free voxel")
    return free[np.argmin(np.sum((free - p_vox) ** 2, axis=1))].astype(np.float64)


def _traversable(sdf: np.ndarray, inflate: float, ends: list[np.ndarray]) -> np.ndarray:
    """Voxels more than `inflate` from obstacles, plus the free voxels within reach of each end point.

    The end points often sit within the clearance (a grasp on a table top); the free ball of radius
    inflate + 1.5 around each lets the path leave / reach them.
    """
    trav = sdf > inflate
    radius = inflate + 1.5
    r = int(np.ceil(radius))
    for end in ends:
        c = np.floor(end + 0.5).astype(np.int64)
        lo = np.maximum(c - r, 0)
        hi = np.minimum(c + r + 1, sdf.shape)
        ii, jj, kk = np.meshgrid(*(np.arange(a, b) for a, b in zip(lo, hi, strict=True)), indexing="ij")
        ball = (ii - end[0]) ** 2 + (jj - end[1]) ** 2 + (kk - end[2]) ** 2 <= radius**2
        sl = (slice(lo[0], hi[0]), slice(lo[1], hi[1]), slice(lo[2], hi[2]))
        trav[sl] |= ball & (sdf[sl] > 0)
    return trav


def collides(points_vox: np.ndarray, blocked: np.ndarray, step: float = 0.1) -> bool:
    """Whether the polyline (voxel coords) enters a `blocked` voxel anywhere, checked every `step` voxels."""
    pts = np.asarray(points_vox, dtype=np.float64)
    if len(pts) == 1:
        dense = pts
    else:
        seg = np.diff(pts, axis=0)
        n = np.maximum(np.ceil(np.linalg.norm(seg, axis=1) / step).astype(np.int64), 1)
        t = np.concatenate([np.arange(k) / k for k in n])
        starts = np.repeat(pts[:-1], n, axis=0)
        dense = np.concatenate([starts + np.repeat(seg, n, axis=0) * t[:, None], pts[-1:]])
    idx = np.clip(np.floor(dense + 0.5).astype(np.int64), 0, np.asarray(blocked.shape) - 1)
    return bool(blocked[idx[:, 0], idx[:, 1], idx[:, 2]].any())


@dataclass(eq=False)
class _Stage:
    name: str
    start: np.ndarray
    goal: np.ndarray
    goal_name: str
    extra_radius: float


def _plan_stage(
    st: _Stage, sdf: np.ndarray, blocked: np.ndarray, cfg: PlannerConfig, adjustments: list[str],
    timings: dict[str, float],
) -> tuple[np.ndarray, np.ndarray]:
    """(initial path, optimised path) of one stage in voxel coordinates, end points exact.

    linear: the straight segment for both; astar: the A* path for both; astar_chomp: A*, then Eq. 1-5.
    """
    if cfg.method == "linear":
        straight = np.stack([st.start, st.goal])
        return straight, resample_polyline(straight, cfg.points_per_path)
    t0 = time.perf_counter()
    inflate = cfg.clearance_vox + st.extra_radius
    ends = [st.start, st.goal]
    s_idx, g_idx = (np.floor(p + 0.5).astype(np.int64) for p in ends)
    path = astar(_traversable(sdf, inflate, ends), s_idx, g_idx, cfg.astar_heuristic)
    if path is None and inflate > 0:
        path = astar(sdf > 0, s_idx, g_idx, cfg.astar_heuristic)
        if path is not None:
            adjustments.append(
                f"{st.name}: no path keeps {inflate:g} voxels from obstacles; planned through free voxels only"
            )
    if path is None:
        raise PlanningError(
            f"{st.name}: the {st.goal_name} at voxel {g_idx.tolist()} is unreachable from voxel {s_idx.tolist()}"
        )
    initial = path.astype(np.float64) if len(path) > 1 else np.zeros((2, 3))  # same voxel: keep both ends
    initial[0], initial[-1] = st.start, st.goal
    timings["astar"] += time.perf_counter() - t0
    if cfg.method == "astar" or len(path) <= 2:  # a straight step is already optimal
        return initial, initial.copy()
    t0 = time.perf_counter()
    resampled = resample_polyline(initial, num_points(path_length(initial), cfg.points_per_path))
    optimised = optimize_path(
        resampled, sdf, cfg.safe_distance_vox + st.extra_radius, w_len=cfg.w_len, w_acc=cfg.w_acc,
        w_cur=cfg.w_cur, w_col=cfg.w_col, eps=cfg.curvature_eps, iterations=cfg.iterations, lr=cfg.lr,
    )
    optimised[0], optimised[-1] = st.start, st.goal
    if collides(optimised, blocked):
        # pull back toward the collision-free A* path until the optimised one is free again
        for frac in (0.5, 0.25, 0.125, 0.0):
            candidate = resampled + frac * (optimised - resampled)
            if not collides(candidate, blocked):
                break
        else:
            candidate = initial
        adjustments.append(f"{st.name}: optimised path touched an obstacle; blended back toward the A* path")
        optimised = candidate
    timings["optimize"] += time.perf_counter() - t0
    return initial, optimised


def _object_voxels(object_voxels: Any, grid: OccupancyGrid) -> np.ndarray | None:
    if object_voxels is None:
        return None
    mask = np.asarray(object_voxels)
    if mask.shape != grid.shape:
        raise InputError(f"object_voxels: expected a bool grid of shape {grid.shape}, got {mask.shape}")
    return mask.astype(bool)


def object_geometry(
    grid: OccupancyGrid, object_voxels: np.ndarray | None, grasp: np.ndarray, object_centre: Any = None,
    object_radius_vox: float | None = None,
) -> tuple[np.ndarray, float]:
    """(object centre in world, object radius in voxels) as plan_pick_and_place uses them.

    The centre is `object_centre`, else the centroid of `object_voxels`, else `grasp`; the radius is
    `object_radius_vox`, else the bounding radius of the voxels about the centre (+ half a voxel), else 0.
    """
    has_object = object_voxels is not None and bool(object_voxels.any())
    if object_centre is not None:
        centre = _point(object_centre, "object_centre", grid)
    elif has_object:
        centre = grid.voxel_to_world(np.argwhere(object_voxels).mean(axis=0))
    else:
        centre = np.asarray(grasp, dtype=np.float64).copy()
    radius = object_radius_vox
    if radius is None:
        radius = 0.0
        if has_object:
            offsets = np.argwhere(object_voxels) - grid.world_to_voxel(centre)
            radius = float(np.sqrt(np.max(np.sum(offsets**2, axis=1)))) + 0.5
    return centre, _number("object_radius_vox", radius, positive=False)


def plan_pick_and_place(
    grid: OccupancyGrid,
    start: Any,
    grasp: Any,
    place: Any,
    num_frames: int = 49,
    object_voxels: Any = None,
    config: PlannerConfig | Mapping | None = None,
    *,
    object_centre: Any = None,
    object_radius_vox: float | None = None,
) -> Plan:
    """Plan approach (start -> grasp), manipulate (grasp -> place, object carried) and return (-> start).

    `object_voxels` (bool grid) are the manipulated object's voxels: never obstacles (the approach ends in
    them, the carried segment moves them, the return starts at them). The object centre (`object_centre`,
    else the centroid of `object_voxels`, else `grasp`) keeps a constant offset to the gripper while carried;
    the carried segment's clearance and safe distance grow by the object's radius (`object_radius_vox`, else
    config.object_radius_vox, else the bounding radius of `object_voxels`). Start, grasp or place inside an
    obstacle is moved to the nearest free voxel and reported in `plan.adjustments`.
    Raises InputError for malformed input and PlanningError (naming the stage) for an unreachable goal.
    """
    t_start = time.perf_counter()
    if not isinstance(grid, OccupancyGrid):
        raise InputError(f"grid: expected an OccupancyGrid, got {type(grid).__name__}")
    if config is None:
        cfg = PlannerConfig.shipped()
    elif isinstance(config, PlannerConfig):
        cfg = config
    else:
        cfg = make_config(config)
    min_frames = MIN_FRAMES_PER_STAGE * len(STAGES) + 1
    if isinstance(num_frames, bool) or not isinstance(num_frames, (int, np.integer)) or num_frames < min_frames:
        raise InputError(f"num_frames: expected an integer >= {min_frames}, got {num_frames!r}")
    points = {name: _point(v, name, grid) for name, v in (("start", start), ("grasp", grasp), ("place", place))}
    obj_mask = _object_voxels(object_voxels, grid)
    has_object = obj_mask is not None and obj_mask.any()
    centre, radius = object_geometry(grid, obj_mask, points["grasp"], object_centre,
                                     object_radius_vox if object_radius_vox is not None else cfg.object_radius_vox)

    timings = {"sdf": 0.0, "astar": 0.0, "optimize": 0.0, "retime": 0.0}
    t0 = time.perf_counter()
    blocked = grid.occupied & ~obj_mask if has_object else grid.occupied
    sdf = compute_sdf(blocked)
    timings["sdf"] = time.perf_counter() - t0

    adjustments: list[str] = []
    vox = {name: grid.world_to_voxel(p) for name, p in points.items()}
    for name, p in vox.items():
        cell = tuple(np.clip(np.floor(p + 0.5).astype(np.int64), 0, np.asarray(grid.shape) - 1))
        if blocked[cell]:
            moved = _nearest_free(sdf, p)
            vox[name] = moved
            old, new = points[name], grid.voxel_to_world(moved)
            points[name] = new
            adjustments.append(f"{name} moved from {_fmt(old)} to {_fmt(new)}: it was inside an obstacle")
    offset = centre - points["grasp"]
    carry_radius = radius + float(np.linalg.norm(offset)) / grid.voxel_size
    stages = [
        _Stage("approach", vox["start"], vox["grasp"], "grasp point", 0.0),
        _Stage("manipulate", vox["grasp"], vox["place"], "place point", carry_radius),
        _Stage("return", vox["place"], vox["start"], "start point", 0.0),
    ]
    initial, optimised = [], []
    for st in stages:
        a, b = _plan_stage(st, sdf, blocked, cfg, adjustments, timings)
        initial.append(grid.voxel_to_world(a))
        optimised.append(grid.voxel_to_world(b))

    t0 = time.perf_counter()
    timed = retime(optimised, num_frames, get_profile(cfg.velocity, cfg.velocity_ramp))
    gripper = timed.positions
    stage = timed.stage
    closed = stage == 1
    obj = np.where(closed[:, None], gripper + offset, centre)
    obj[stage == 2] = points["place"] + offset
    timings["retime"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start
    return Plan(
        gripper_xyz=gripper.astype(np.float32),
        object_xyz=obj.astype(np.float32),
        gripper_closed=closed,
        stage=stage.astype(np.int8),
        initial_paths=[p.astype(np.float32) for p in initial],
        optimized_paths=[p.astype(np.float32) for p in optimised],
        speeds_before=timed.speeds_before.astype(np.float32),
        speeds_after=timed.speeds_after.astype(np.float32),
        adjustments=adjustments,
        timings=timings,
    )


def warmup() -> float:
    """Compile (or load from numba's cache) every kernel on a tiny scene; returns the seconds it took."""
    t0 = time.perf_counter()
    occ = np.zeros((8, 8, 8), dtype=bool)
    occ[4, :, :3] = True
    grid = OccupancyGrid(occ, np.zeros(3), 1.0)
    plan_pick_and_place(grid, (1.5, 1.5, 4.5), (6.5, 6.5, 4.5), (6.5, 1.5, 4.5), num_frames=10)
    return time.perf_counter() - t0
