"""Stage 1: point maps and the camera for a whole clip (VGGT over the sequence, Bridge depth, exact depth)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from md3d.data.labelling.filters import NO_GEOMETRY, Rejected
from md3d.errors import CheckpointError, DataError
from md3d.geometry import as_intrinsics, scale_intrinsics, unproject

if TYPE_CHECKING:
    from md3d.data.bridge import BridgeEpisode

# Bridge's main camera (Logitech C920 at 640x480, SimplerEnv's calibration; ../shared/data/bridge_camera/).
BRIDGE_C920 = (623.588, 623.588, 319.501, 239.545)
BRIDGE_C920_SIZE = (640, 480)


@dataclass
class ClipGeometry:
    """Per-frame points (T, H, W, 3) in the first camera's frame, confidence (T, H, W), intrinsics K (3, 3)."""

    points: np.ndarray
    confidence: np.ndarray
    K: np.ndarray
    metric: bool
    estimator: str

    def valid(self, t: int) -> np.ndarray:
        """(H, W) bool: pixels of frame t that hold a usable point."""
        p = self.points[t]
        return (self.confidence[t] > 0) & np.isfinite(p).all(-1) & (np.nan_to_num(p[..., 2]) > 0)

    @property
    def median_depth(self) -> float:
        """Median depth of the first frame's valid points: the scale that relative thresholds refer to."""
        z = self.points[0][..., 2][self.valid(0)]
        return float(np.median(z)) if z.size else 1.0


class PointMapEstimator(Protocol):
    """Turns a Bridge episode into the clip's point maps and camera."""

    name: str

    def __call__(self, episode: BridgeEpisode) -> ClipGeometry:
        """Point maps of every frame of `episode` in its first camera's frame."""
        ...


def _episode_intrinsics(
    episode: BridgeEpisode, intrinsics: Sequence[float] | None, size: Sequence[int], hw: tuple[int, int]
) -> np.ndarray:
    """The episode's own K if it has one, else `intrinsics` given at `size` (W, H) scaled to the frames."""
    if episode.K is not None:
        return as_intrinsics(episode.K)
    if intrinsics is None:
        raise DataError(f"{episode.id}: no intrinsics in the episode and none configured (pointmap.intrinsics)")
    w0, h0 = (int(s) for s in size)
    return scale_intrinsics(as_intrinsics(list(intrinsics)), hw[1] / w0, hw[0] / h0)


class DepthPointMaps:
    """Unproject recorded depth (Bridge's depth_images0, or exact synthetic depth) with known intrinsics.

    The camera is fixed during a Bridge episode, so every frame's points are already in the first
    camera's frame. Intrinsics: the episode's own K where it has one (synthetic), else `intrinsics`
    [fx, fy, cx, cy] given for images of `intrinsics_size` (W, H), scaled to the frames.
    """

    def __init__(
        self,
        intrinsics: Sequence[float] | None = BRIDGE_C920,
        intrinsics_size: Sequence[int] = BRIDGE_C920_SIZE,
        min_depth: float = 1e-3,
        max_depth: float | None = None,
        name: str = "depth",
    ) -> None:
        self.intrinsics = None if intrinsics is None else [float(v) for v in intrinsics]
        self.intrinsics_size = tuple(intrinsics_size)
        self.min_depth = float(min_depth)
        self.max_depth = None if max_depth is None else float(max_depth)
        self.name = name

    def __call__(self, episode: BridgeEpisode) -> ClipGeometry:
        """Point maps from the episode's depth frames; Rejected (no_geometry) if it has none."""
        depth = episode.depth
        if depth is None:
            raise Rejected(NO_GEOMETRY, f"pointmap={self.name} needs depth images, {episode.id} has none")
        depth = np.asarray(depth, dtype=np.float32)
        hw = depth.shape[1:3]
        K = _episode_intrinsics(episode, self.intrinsics, self.intrinsics_size, hw)
        ok = np.isfinite(depth) & (depth > self.min_depth)
        if self.max_depth is not None:
            ok &= depth < self.max_depth
        points = np.stack([unproject(np.where(ok[t], depth[t], 0.0), K) for t in range(len(depth))])
        return ClipGeometry(points.astype(np.float32), ok.astype(np.float32), K, metric=True, estimator=self.name)


class VGGTPointMaps:
    """The paper's choice: VGGT over the whole frame sequence (up to scale), via md3d.perception's adapter.

    All frames go through the network together so that the point maps share one frame (the first
    camera's) and one scale. Needs the `vggt` package and a local checkpoint directory.
    """

    def __init__(self, checkpoint_dir: str, device: str = "cpu", min_confidence: float = 1.0, name: str = "vggt") -> None:
        self.checkpoint_dir = checkpoint_dir
        self.device = device
        self.min_confidence = float(min_confidence)
        self.name = name
        self._source = None

    def __call__(self, episode: BridgeEpisode) -> ClipGeometry:
        """Point maps of every frame from one VGGT pass over the sequence."""
        if self._source is None:
            try:
                from md3d.perception.sources.vggt import VGGTSource
            except ImportError as exc:
                raise CheckpointError(f"pointmap=vggt: md3d.perception's VGGT adapter is unavailable ({exc})") from exc
            self._source = VGGTSource(checkpoint_dir=self.checkpoint_dir, device=self.device)
        predict = getattr(self._source, "predict_sequence", None)
        if predict is None:
            raise CheckpointError("pointmap=vggt: this md3d.perception VGGT adapter has no predict_sequence()")
        maps = predict(list(episode.frames))
        points = np.stack([m.points for m in maps]).astype(np.float32)
        conf = np.stack([np.where(m.confidence >= self.min_confidence, m.confidence, 0.0) for m in maps])
        return ClipGeometry(points, conf.astype(np.float32), np.asarray(maps[0].K), metric=False, estimator=self.name)
