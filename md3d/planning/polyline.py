"""Polyline arc-length helpers shared by the optimiser and time reallocation."""

from __future__ import annotations

import numpy as np


def cumulative_length(points: np.ndarray) -> np.ndarray:
    """Arc length (M,) from the first point to each point of a polyline (M, 3)."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 2:
        return np.zeros(len(pts))
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])


def path_length(points: np.ndarray) -> float:
    """Total Euclidean length of a polyline (M, 3)."""
    return float(cumulative_length(points)[-1]) if len(points) else 0.0


def points_at_length(points: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points (K, 3) at arc lengths `s` (K,) along a polyline (M, 3), by linear interpolation."""
    pts = np.asarray(points, dtype=np.float64)
    cum = cumulative_length(pts)
    s = np.asarray(s, dtype=np.float64)
    if len(pts) == 1 or cum[-1] <= 0:
        return np.repeat(pts[:1], len(s), axis=0)
    # drop zero-length steps so np.interp sees strictly increasing abscissae
    keep = np.concatenate([[True], np.diff(cum) > 0])
    cum, pts = cum[keep], pts[keep]
    return np.stack([np.interp(s, cum, pts[:, d]) for d in range(3)], axis=-1)


def resample_polyline(points: np.ndarray, n: int) -> np.ndarray:
    """`n` points equally spaced in arc length along a polyline, keeping both endpoints exactly."""
    pts = np.asarray(points, dtype=np.float64)
    out = points_at_length(pts, np.linspace(0.0, path_length(pts), n))
    out[0], out[-1] = pts[0], pts[-1]
    return out
