"""The episode schema (docs/architecture.md, Episode schema): one manipulation clip with its 3D labels."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from md3d.errors import DataError

SCHEMA_VERSION = 1

# meta.json keys every episode carries (more may be present, e.g. gripper_rgb for synthetic episodes).
REQUIRED_META = (
    "instruction",
    "object_name",
    "fps",
    "source",
    "grasp_frame",
    "release_frame",
    "object_radius",
    "gripper_radius",
    "image_size",
    "estimators",
)

_KEY_RE = re.compile(r"^[A-Za-z0-9_-]+$")


def make_key(source: str, episode_id: str | int) -> str:
    """Build a WebDataset key `<source>-<episode id>` (no dots; other odd characters become '_')."""
    raw = f"{source}-{episode_id}"
    return re.sub(r"[^A-Za-z0-9_-]", "_", raw)


def key_source(key: str) -> str:
    """The source part of a `make_key` key (what the episode came from: synthetic, bridge, md3d_sample, ...)."""
    return str(key).split("-", 1)[0]


@dataclass
class Episode:
    """One episode: T RGB frames, 3D gripper/object tracks in the first camera's frame, and metadata.

    frames   (T, H, W, 3) uint8 RGB
    gripper  (T, 3) float32, finger midpoint, camera frame (metres, or scene units for VGGT labels)
    object   (T, 3) float32, object centre
    closed   (T,) bool, gripper closed
    mask     (H, W) bool, first-frame object mask
    K        (3, 3) float32 intrinsics for the frames' resolution
    meta     dict with at least REQUIRED_META
    latents  optional cached VAE latents per backbone name
    """

    key: str
    frames: np.ndarray
    gripper: np.ndarray
    object: np.ndarray
    closed: np.ndarray
    mask: np.ndarray
    K: np.ndarray
    meta: dict[str, Any]
    latents: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.frames = np.asarray(self.frames)
        self.gripper = np.asarray(self.gripper, dtype=np.float32)
        self.object = np.asarray(self.object, dtype=np.float32)
        self.closed = np.asarray(self.closed).astype(bool)
        self.mask = np.asarray(self.mask).astype(bool)
        self.K = np.asarray(self.K, dtype=np.float32)
        self.validate()

    @property
    def num_frames(self) -> int:
        """Number of frames T."""
        return int(self.frames.shape[0])

    @property
    def instruction(self) -> str:
        """The language instruction."""
        return str(self.meta["instruction"])

    def validate(self) -> None:
        """Raise DataError naming the first member that violates the schema."""
        if not _KEY_RE.match(self.key):
            raise DataError(f"episode key {self.key!r}: only letters, digits, '-' and '_' allowed")
        f = self.frames
        if f.ndim != 4 or f.shape[-1] != 3 or f.dtype != np.uint8:
            raise DataError(f"{self.key}: frames must be uint8 (T, H, W, 3), got {f.dtype} {f.shape}")
        t, h, w = f.shape[:3]
        for name in ("gripper", "object"):
            a = getattr(self, name)
            if a.shape != (t, 3):
                raise DataError(f"{self.key}: {name} must be ({t}, 3), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise DataError(f"{self.key}: {name} has non-finite values")
        if self.closed.shape != (t,):
            raise DataError(f"{self.key}: closed must be ({t},), got {self.closed.shape}")
        if self.mask.shape != (h, w):
            raise DataError(f"{self.key}: mask must be ({h}, {w}), got {self.mask.shape}")
        if self.K.shape != (3, 3):
            raise DataError(f"{self.key}: K must be (3, 3), got {self.K.shape}")
        missing = [k for k in REQUIRED_META if k not in self.meta]
        if missing:
            raise DataError(f"{self.key}: meta.json lacks {', '.join(missing)}")
