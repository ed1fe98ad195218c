"""`TrajectoryCondition`: the trajectory a video follows, one typed value from the plan (or a batch) to the latent edit."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from md3d.errors import InputError
from md3d.geometry import as_intrinsics, scale_intrinsics


def _array(x: Any, dtype: Any) -> np.ndarray:
    """A numpy copy of an array or (CPU/GPU) tensor."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.array(x, dtype=dtype)


@dataclass(frozen=True, eq=False)
class TrajectoryCondition:
    """Gripper and object tracks with everything needed to paint them, at one image resolution.

    K (3, 3) are the intrinsics at the resolution of `object_mask` (H, W) (the video's, once
    `to_resolution` was applied); `gripper_xyz` / `object_xyz` (T, 3) are sphere centres in that camera's
    frame, `closed` (T,) the gripper state, the radii are the spheres' in the same units; `fps` is the
    clip's frame rate (None: the backbone's sampling fps). Validated once here, so a swapped or
    mis-shaped track fails at construction and not deep inside a backbone.
    """

    K: np.ndarray
    gripper_xyz: np.ndarray
    object_xyz: np.ndarray
    closed: np.ndarray
    object_mask: np.ndarray
    object_radius: float
    gripper_radius: float
    fps: float | None = None

    def __post_init__(self) -> None:
        g = _array(self.gripper_xyz, np.float32)
        o = _array(self.object_xyz, np.float32)
        if g.ndim != 2 or g.shape[1] != 3 or len(g) < 1:
            raise InputError(f"trajectory: gripper_xyz must be (T, 3), got {g.shape}")
        if o.shape != g.shape:
            raise InputError(f"trajectory: object_xyz must be {g.shape} like gripper_xyz, got {o.shape}")
        closed = _array(self.closed, np.float32).reshape(-1) > 0.5
        if closed.shape != (len(g),):
            raise InputError(f"trajectory: closed must have one flag per frame ({len(g)}), got {closed.shape[0]}")
        mask = _array(self.object_mask, np.float32)
        if mask.ndim != 2:
            raise InputError(f"trajectory: object_mask must be (H, W), got {mask.shape}")
        try:
            K = as_intrinsics(_array(self.K, np.float64))
        except (ValueError, TypeError) as exc:
            raise InputError(f"trajectory: K: {exc}") from exc
        radii = {}
        for name in ("object_radius", "gripper_radius"):
            value = float(_array(getattr(self, name), np.float64).reshape(-1)[0])
            if not np.isfinite(value) or value <= 0:
                raise InputError(f"trajectory: {name} must be a positive number, got {value}")
            radii[name] = value
        if not (np.isfinite(g).all() and np.isfinite(o).all()):
            raise InputError("trajectory: gripper_xyz / object_xyz contain NaN or inf")
        fps = None if self.fps is None else float(_array(self.fps, np.float64).reshape(-1)[0])
        if fps is not None and not fps > 0:
            raise InputError(f"trajectory: fps must be positive, got {fps}")
        for name, value in (("K", K), ("gripper_xyz", g), ("object_xyz", o), ("closed", closed),
                            ("object_mask", mask), ("fps", fps), *radii.items()):
            object.__setattr__(self, name, value)

    @property
    def num_frames(self) -> int:
        """Frames T of the trajectory."""
        return int(self.gripper_xyz.shape[0])

    @property
    def size(self) -> tuple[int, int]:
        """(height, width) the intrinsics and the mask are at."""
        return int(self.object_mask.shape[0]), int(self.object_mask.shape[1])

    def to_resolution(self, height: int, width: int) -> TrajectoryCondition:
        """The same trajectory for frames resized to (height, width): K scaled, mask resized by area (a
        pixel is on when the object covers any part of it, so a thin or small object never vanishes)."""
        from md3d.latent_edit.pooling import resize_mask_covered

        h0, w0 = self.size
        if (h0, w0) == (height, width):
            return self
        mask = resize_mask_covered(self.object_mask, height, width)
        return dataclasses.replace(self, K=scale_intrinsics(self.K, width / w0, height / h0), object_mask=mask)

    def window(self, x0: int, y0: int, width: int, height: int) -> TrajectoryCondition:
        """The same trajectory in a (height, width) window of the image whose top-left pixel is (x0, y0)
        (negative or reaching past the image when it is padded): K shifted, the mask cut (zero outside)."""
        from md3d.latent_edit.pooling import window_mask

        mask = window_mask(self.object_mask, x0, y0, width, height)
        K = self.K.copy()
        K[0, 2] -= x0
        K[1, 2] -= y0
        return dataclasses.replace(self, K=K, object_mask=mask)

    def with_tracks(self, gripper_xyz: Any, object_xyz: Any, closed: Any) -> TrajectoryCondition:
        """The same scene with other tracks (e.g. re-planned)."""
        return dataclasses.replace(self, gripper_xyz=gripper_xyz, object_xyz=object_xyz, closed=closed)

    @classmethod
    def from_plan(cls, plan: Any, K: Any, object_mask: Any, object_radius: float, gripper_radius: float,
                  fps: float | None = None) -> TrajectoryCondition:
        """The condition of an `md3d.planning.Plan` (its gripper_xyz, object_xyz, gripper_closed) in a scene."""
        return cls(K=K, gripper_xyz=plan.gripper_xyz, object_xyz=plan.object_xyz, closed=plan.gripper_closed,
                   object_mask=object_mask, object_radius=object_radius, gripper_radius=gripper_radius, fps=fps)

    @classmethod
    def from_batch(cls, batch: dict, i: int) -> TrajectoryCondition:
        """Sample `i` of a batch in the DataModule's format (K, gripper, object, closed, mask, radii, fps)."""
        fps = batch.get("fps")
        return cls(K=batch["K"][i], gripper_xyz=batch["gripper"][i], object_xyz=batch["object"][i],
                   closed=batch["closed"][i], object_mask=batch["mask"][i],
                   object_radius=batch["object_radius"][i], gripper_radius=batch["gripper_radius"][i],
                   fps=None if fps is None else fps[i])
