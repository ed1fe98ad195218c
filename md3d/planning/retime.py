"""Path-aware time reallocation: frames shared among stages by arc length, spaced by a velocity profile."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from md3d.errors import InputError
from md3d.planning.polyline import path_length, points_at_length
from md3d.planning.velocity import VelocityProfile

MIN_FRAMES_PER_STAGE = 2


def split_frames(lengths: list[float], moving_frames: int) -> list[int]:
    """Frames per stage, proportional to arc length (largest remainder), at least 2 each, summing exactly."""
    k = len(lengths)
    if moving_frames < MIN_FRAMES_PER_STAGE * k:
        raise InputError(
            f"num_frames: expected at least {MIN_FRAMES_PER_STAGE * k + 1} frames for {k} stages, "
            f"got {moving_frames + 1}"
        )
    lengths_arr = np.maximum(np.asarray(lengths, dtype=np.float64), 0.0)
    total = lengths_arr.sum()
    ideal = np.full(k, moving_frames / k) if total <= 0 else moving_frames * lengths_arr / total
    counts = np.maximum(MIN_FRAMES_PER_STAGE, np.floor(ideal)).astype(np.int64)
    rest = ideal - counts
    while counts.sum() < moving_frames:
        i = int(np.argmax(rest))
        counts[i] += 1
        rest[i] -= 1.0
    while counts.sum() > moving_frames:
        rest_masked = np.where(counts > MIN_FRAMES_PER_STAGE, rest, np.inf)
        i = int(np.argmin(rest_masked))
        counts[i] -= 1
        rest[i] += 1.0
    return counts.tolist()


@dataclass(eq=False)
class Retimed:
    """Frames after reallocation: positions (T, 3), stage (T,) int8, speeds before/after (T,) per frame."""

    positions: np.ndarray
    stage: np.ndarray
    speeds_before: np.ndarray
    speeds_after: np.ndarray
    frames_per_stage: list[int]


def _frame_speeds(positions: np.ndarray) -> np.ndarray:
    speeds = np.zeros(len(positions))
    speeds[1:] = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    return speeds


def _by_index(path: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Points at fractional point index u * (M - 1): the timing the path's points had before retiming."""
    idx = np.arange(len(path), dtype=np.float64)
    x = u * (len(path) - 1)
    return np.stack([np.interp(x, idx, path[:, d]) for d in range(3)], axis=-1)


def retime(paths: list[np.ndarray], num_frames: int, profile: VelocityProfile) -> Retimed:
    """Place `num_frames` frames along consecutive `paths` so each stage's speed follows `profile`.

    Frame 0 is the first path's start; stage k then gets n_k frames at progress u = j / n_k (j = 1..n_k),
    its last frame on the stage's end point. Before: the same frames at uniform point index (one point per
    time step, as the optimiser left them); after: at arc length L_k * profile.progress(u). Speeds are the
    distance between consecutive frames (frame 0 has speed 0), in the paths' units per frame.
    """
    paths = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in paths]
    lengths = [path_length(p) for p in paths]
    counts = split_frames(lengths, int(num_frames) - 1)
    after = [paths[0][:1]]
    before = [paths[0][:1]]
    stage = [np.zeros(1, dtype=np.int8)]
    for k, (path, length, n) in enumerate(zip(paths, lengths, counts, strict=True)):
        u = np.arange(1, n + 1, dtype=np.float64) / n
        s = length * np.clip(profile.progress(u), 0.0, 1.0)
        pts = points_at_length(path, s)
        pts[-1] = path[-1]
        after.append(pts)
        before.append(_by_index(path, u))
        stage.append(np.full(n, k, dtype=np.int8))
    positions = np.concatenate(after)
    return Retimed(
        positions=positions,
        stage=np.concatenate(stage),
        speeds_before=_frame_speeds(np.concatenate(before)),
        speeds_after=_frame_speeds(positions),
        frames_per_stage=counts,
    )
