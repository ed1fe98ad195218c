"""Stages 4-5 geometry: the object's 3D centre and radius from its mask, and its relatively-static track."""

from __future__ import annotations

import numpy as np


def object_from_mask(points: np.ndarray, valid: np.ndarray, mask: np.ndarray, percentile: float = 5.0) -> tuple[np.ndarray, float] | None:
    """Centre (3,) and radius of the object's robust 3D box (percentiles of its masked points).

    The radius is the largest side of that box, as the paper (and DESIGN section 5) define it.
    None when the mask holds no valid point.
    """
    sel = np.asarray(mask, bool) & np.asarray(valid, bool)
    pts = points[sel].astype(np.float64)
    if len(pts) == 0:
        return None
    lo = np.percentile(pts, percentile, axis=0)
    hi = np.percentile(pts, 100.0 - percentile, axis=0)
    return (lo + hi) / 2.0, float((hi - lo).max())


def relatively_static_track(centre: np.ndarray, gripper: np.ndarray, grasp: int, release: int | None) -> np.ndarray:
    """(T, 3) object track: static until the grasp, carried at a constant offset from the gripper, then static."""
    gripper = np.asarray(gripper, dtype=np.float64)
    T = len(gripper)
    end = T if release is None else min(release, T)
    track = np.repeat(np.asarray(centre, dtype=np.float64)[None], T, axis=0)
    offset = np.asarray(centre, dtype=np.float64) - gripper[grasp]
    track[grasp:end] = gripper[grasp:end] + offset
    if end < T:
        track[end:] = track[end - 1]
    return track.astype(np.float32)
