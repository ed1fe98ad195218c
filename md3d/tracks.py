"""`PickPlaceTracks`: the per-frame gripper and object tracks of a pick-and-place, shared by a plan and a motion;
`relatively_static_track`: the object's track that follows from the gripper's (curation and sampling)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(eq=False)
class PickPlaceTracks:
    """Per-frame tracks in the camera frame (docs/architecture.md, Conventions): `gripper_xyz` / `object_xyz` (T, 3) float32,
    `gripper_closed` (T,) bool, `stage` (T,) int8 (0 approach, 1 manipulate, 2 return)."""

    gripper_xyz: np.ndarray
    object_xyz: np.ndarray
    gripper_closed: np.ndarray
    stage: np.ndarray

    def __post_init__(self) -> None:
        self.gripper_xyz = np.asarray(self.gripper_xyz, dtype=np.float32)
        self.object_xyz = np.asarray(self.object_xyz, dtype=np.float32)
        self.gripper_closed = np.asarray(self.gripper_closed, dtype=bool)
        self.stage = np.asarray(self.stage, dtype=np.int8)

    @property
    def num_frames(self) -> int:
        """Number of frames T."""
        return int(self.gripper_xyz.shape[0])

    @property
    def grasp_frame(self) -> int:
        """First closed frame (-1 if the gripper never closes)."""
        idx = np.flatnonzero(self.gripper_closed)
        return int(idx[0]) if len(idx) else -1

    @property
    def release_frame(self) -> int:
        """First open frame after the grasp (-1 if the gripper never reopens)."""
        g = self.grasp_frame
        if g < 0:
            return -1
        idx = np.flatnonzero(~self.gripper_closed[g:])
        return int(g + idx[0]) if len(idx) else -1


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
