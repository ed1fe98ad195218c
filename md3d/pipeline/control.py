"""Control levels: the 3D motion a video follows, from the planner (keypoints, affordance) or a given trajectory.

Keypoint control plans from the object and target clicks; affordance control moves the grasp point (the
perception stage lifts the grasp click to 3D); full-trajectory control takes the gripper path from a file
and skips planning. In every case the object follows the paper's relatively-static assumption: it rests
until the grasp, moves rigidly with the gripper while the gripper is closed, and rests after the release.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from md3d.errors import InputError
from md3d.tracks import PickPlaceTracks, relatively_static_track

if TYPE_CHECKING:
    from md3d.planning import Plan

APPROACH, MANIPULATE, RETURN = 0, 1, 2


@dataclass(eq=False)
class Motion(PickPlaceTracks):
    """What the video is generated from: the tracks (md3d.tracks.PickPlaceTracks) and where they came from."""

    source: str  # "planner" or "trajectory"
    plan: Plan | None = None  # when planned
    meta: dict[str, Any] = field(default_factory=dict)


def motion_from_plan(plan: Plan) -> Motion:
    """Wrap a planner result (md3d.planning.Plan) without changing any of its arrays."""
    return Motion(plan.gripper_xyz, plan.object_xyz, plan.gripper_closed, plan.stage, "planner", plan=plan)


def carry_object(gripper_xyz: np.ndarray, closed: np.ndarray, object_centre: np.ndarray) -> np.ndarray:
    """Object track by the relatively-static assumption (the curation's own, `md3d.tracks`): at rest until the
    first closed frame, a rigid offset from the gripper while closed, at rest after the release."""
    closed = np.asarray(closed, dtype=bool)
    idx = np.flatnonzero(closed)
    if not len(idx):
        return np.repeat(np.asarray(object_centre, dtype=np.float32)[None], len(closed), axis=0)
    reopened = np.flatnonzero(~closed[idx[0] :])
    release = int(idx[0] + reopened[0]) if len(reopened) else None
    return relatively_static_track(object_centre, gripper_xyz, int(idx[0]), release)


def infer_closed(gripper_xyz: np.ndarray, grasp_point: np.ndarray, place_point: np.ndarray | None) -> np.ndarray:
    """Closed flags for a given gripper path: closed from its nearest approach to the grasp point to its
    nearest approach (after that) to the place point; without a place point, to the end."""
    g = np.asarray(gripper_xyz, dtype=np.float64)
    grasp = int(np.argmin(np.linalg.norm(g - np.asarray(grasp_point, dtype=np.float64), axis=1)))
    release = len(g) - 1
    if place_point is not None:
        rest = np.linalg.norm(g[grasp:] - np.asarray(place_point, dtype=np.float64), axis=1)
        release = grasp + int(np.argmin(rest))
    closed = np.zeros(len(g), dtype=bool)
    closed[grasp : release + 1] = True
    return closed


def stages_from_closed(closed: np.ndarray) -> np.ndarray:
    """Stage per frame from closed flags: approach before the grasp, manipulate while closed, return after."""
    closed = np.asarray(closed, dtype=bool)
    stage = np.full(len(closed), APPROACH, dtype=np.int8)
    idx = np.flatnonzero(closed)
    if len(idx):
        stage[idx[0] : idx[-1] + 1] = MANIPULATE
        stage[idx[-1] + 1 :] = RETURN
    return stage


def read_trajectory_file(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a trajectory file: 'points' (N, 2|3), optional 'closed' (N,), 'object' (N, 3), 'stage' (N,).

    Formats: .npy / .csv / .txt (one row per frame: x y z camera coordinates, or u v pixels); .npz
    (keys gripper_xyz|gripper|points|uv, optional gripper_closed|closed, object_xyz|object; a plan.npz
    from an earlier run works); .json (a list of rows, or an object with the same keys as .npz).
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"trajectory: no such file {p}")
    suffix = p.suffix.lower()
    try:
        if suffix == ".npy":
            data: dict[str, Any] = {"points": np.load(p, allow_pickle=False)}
        elif suffix in (".csv", ".txt"):
            data = {"points": np.loadtxt(p, delimiter="," if suffix == ".csv" else None, ndmin=2)}
        elif suffix == ".npz":
            with np.load(p, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        elif suffix == ".json":
            raw = json.loads(p.read_text())
            data = raw if isinstance(raw, dict) else {"points": raw}
        else:
            raise InputError(f"trajectory: {p.name}: unsupported format (use .npy, .npz, .json, .csv or .txt)")
    except (ValueError, OSError, json.JSONDecodeError) as exc:
        raise InputError(f"trajectory: cannot read {p} ({exc})") from exc
    key = next((k for k in ("gripper_xyz", "gripper", "points", "uv", "pixels") if k in data), None)
    if key is None:
        raise InputError(f"trajectory: {p.name} has none of gripper_xyz, gripper, points, uv")
    out = {"points": _numbers(data[key], key, p, np.float64)}
    optional = (("closed", ("gripper_closed", "closed"), np.float64), ("object", ("object_xyz", "object"), np.float64),
                ("stage", ("stage",), np.int64))
    for name, keys, dtype in optional:
        k = next((k for k in keys if k in data), None)
        if k is not None:
            out[name] = _numbers(data[k], k, p, dtype)
    for name in ("points", "object"):
        if name in out and not np.all(np.isfinite(out[name])):
            raise InputError(f"trajectory: {p.name}: '{name}' has NaN or infinite values (every row must be "
                             "finite numbers)")
    if "closed" in out:
        if not np.isin(out["closed"], (0.0, 1.0)).all():
            raise InputError(f"trajectory: {p.name}: closed flags must be 0/1 or true/false")
        out["closed"] = out["closed"].astype(bool)
    return out


def _numbers(value: Any, key: str, path: Path, dtype: Any) -> np.ndarray:
    """A trajectory file entry as a numeric array; InputError naming the key for text or ragged rows."""
    try:
        return np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        shown = repr(value)[:60]
        raise InputError(f"trajectory: {path.name}: '{key}' must hold numbers, got {shown} ({exc})") from None


def check_trajectory_shape(points: np.ndarray) -> np.ndarray:
    """The points as float64 (N, 2|3) with N >= 2; InputError otherwise."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3) or len(pts) < 2:
        raise InputError(f"trajectory: expected (N, 3) camera points or (N, 2) pixels with N >= 2, got shape {pts.shape}")
    return pts


def lift_trajectory(points: np.ndarray, point_map: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3) from a given trajectory: (N, 3) unchanged, (N, 2) pixels via the point map."""
    pts = check_trajectory_shape(points)
    if not np.all(np.isfinite(pts)):
        raise InputError("trajectory: contains NaN or infinite values")
    if pts.shape[1] == 3:
        if np.any(pts[:, 2] <= 0):
            raise InputError("trajectory: camera points need z > 0 (in front of the camera)")
        return pts
    h, w = point_map.shape[:2]
    uv = np.rint(pts).astype(np.int64)
    bad = np.flatnonzero((uv[:, 0] < 0) | (uv[:, 0] >= w) | (uv[:, 1] < 0) | (uv[:, 1] >= h))
    if len(bad):
        raise InputError(f"trajectory: pixel {pts[bad[0]].tolist()} (row {bad[0]}) is outside the {w}x{h} image")
    xyz = point_map[uv[:, 1], uv[:, 0]].astype(np.float64)
    bad = np.flatnonzero(~np.all(np.isfinite(xyz), axis=1) | (xyz[:, 2] <= 0))
    if len(bad):
        raise InputError(f"trajectory: pixel {pts[bad[0]].tolist()} (row {bad[0]}) has no depth in the point map")
    return xyz


def motion_from_trajectory(
    path: str | os.PathLike,
    point_map: np.ndarray,
    object_centre: np.ndarray,
    grasp_point: np.ndarray,
    place_point: np.ndarray | None,
) -> Motion:
    """Full-trajectory control: the file's gripper path used unchanged; closed flags and the object track
    from the file when it has them, else inferred (nearest approach to grasp / place; relatively static)."""
    data = read_trajectory_file(path)
    gripper = lift_trajectory(data["points"], point_map)
    n = len(gripper)
    if "closed" in data:
        closed = np.asarray(data["closed"]).astype(bool).reshape(-1)
        if closed.shape != (n,):
            raise InputError(f"trajectory: closed flags must be ({n},), got {closed.shape}")
    else:
        closed = infer_closed(gripper, grasp_point, place_point)
    if "object" in data:
        obj = np.asarray(data["object"], dtype=np.float64)
        if obj.shape != (n, 3) or not np.all(np.isfinite(obj)):
            raise InputError(f"trajectory: object track must be finite ({n}, 3), got {obj.shape}")
    else:
        obj = carry_object(gripper, closed, object_centre)
    stage = stages_from_closed(closed)
    if "stage" in data and np.shape(data["stage"]) == (n,):
        stage = np.asarray(data["stage"], dtype=np.int8)
    return Motion(gripper, obj, closed, stage, "trajectory", meta={"file": str(path)})

