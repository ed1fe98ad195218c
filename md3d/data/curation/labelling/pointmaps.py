"""Stage 1: point maps and the camera for a whole clip (VGGT over the sequence, Bridge depth, exact depth)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from md3d.data.curation.filters import NO_GEOMETRY, Rejected
from md3d.errors import DataError
from md3d.geometry import as_intrinsics, scale_intrinsics, unproject

if TYPE_CHECKING:
    from md3d.data.curation.bridge import BridgeEpisode

# Bridge's main camera (Logitech C920 at 640x480, SimplerEnv's calibration).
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
    """The paper's choice: VGGT over the whole frame sequence in one pass (up to scale).

    All frames go through the network together, so the point maps share one frame (the first camera's,
    VGGT's world) and one scale: each frame's depth head is unprojected with its own decoded intrinsics and
    moved to the first camera's frame with its predicted extrinsics (`static_camera=True` skips that,
    trusting that Bridge's camera does not move). md3d.perception's VGGT adapter supplies the loading,
    preprocessing and pose-encoding decoding; `model` may be any module with VGGT's call signature (tests).
    """

    def __init__(self, checkpoint_dir: str | None = None, device: str = "cpu", resolution: int = 518,
                 conf_percentile: float = 20.0, min_confidence: float = 1.0, static_camera: bool = False,
                 model: Any = None, name: str = "vggt") -> None:
        self.checkpoint_dir = checkpoint_dir
        self.device = device
        self.resolution = int(resolution)
        self.conf_percentile = float(conf_percentile)
        self.min_confidence = float(min_confidence)
        self.static_camera = bool(static_camera)
        self.name = name
        self._model = model

    def load(self) -> Any:
        """The VGGT network (CheckpointError naming how to install it and where the weights go)."""
        if self._model is None:
            from md3d.perception.sources.vggt import load_vggt

            self._model = load_vggt(self.checkpoint_dir, self.device)
        return self._model

    def __call__(self, episode: BridgeEpisode) -> ClipGeometry:
        """Point maps of every frame from one VGGT pass over the sequence."""
        import torch

        from md3d.perception.sources.vggt import preprocess

        model = self.load()
        try:
            device = next(model.parameters()).device
        except (StopIteration, AttributeError):
            device = torch.device("cpu")
        frames = episode.frames
        x = torch.cat([preprocess(f, self.resolution) for f in frames])[None].to(device)  # (1, S, 3, h, w)
        with torch.inference_mode():
            outputs = model(x)
        return vggt_outputs_to_clip(outputs, frames.shape[1:3], self.conf_percentile, self.min_confidence,
                                    self.static_camera, self.name)


def vggt_outputs_to_clip(outputs: Any, image_hw: tuple[int, int], conf_percentile: float = 20.0,
                         min_confidence: float = 1.0, static_camera: bool = False, name: str = "vggt") -> ClipGeometry:
    """ClipGeometry from VGGT outputs for S frames {depth (1,S,h,w,1), depth_conf (1,S,h,w), pose_enc (1,S,9)}.

    Depth and confidence are resized to the input (H, W); intrinsics decoded per frame (the first frame's K
    is the clip's); points moved into the first camera's frame with the extrinsics of the pose encoding
    ([t (3), quaternion x, y, z, w (4), fov_h, fov_w], camera-from-world); low confidence set to 0.
    """
    import torch
    import torch.nn.functional as F
    from scipy.spatial.transform import Rotation

    from md3d.perception.sources.vggt import intrinsics_from_pose_encoding

    depth = torch.as_tensor(outputs["depth"]).detach().float().cpu()[0, ..., 0]  # (S, h, w)
    conf = torch.as_tensor(outputs["depth_conf"]).detach().float().cpu()[0]
    pose = torch.as_tensor(outputs["pose_enc"]).detach().double().cpu()[0].numpy()  # (S, 9)
    S, h, w = depth.shape
    H, W = image_hw
    up = F.interpolate(torch.stack([depth, conf], 1), size=(H, W), mode="bilinear", align_corners=False).numpy()
    Ks = [scale_intrinsics(k, W / w, H / h) for k in intrinsics_from_pose_encoding(pose, (h, w))]
    z, c = up[:, 0], up[:, 1]
    ok = np.isfinite(z) & (z > 0) & np.isfinite(c)
    if not ok.any():
        raise DataError("pointmap=vggt: no positive depth predicted for the clip")
    threshold = max(float(min_confidence), float(np.percentile(c[ok], conf_percentile)) if conf_percentile > 0 else 0.0)
    conf_out = np.where(ok & (c >= threshold), np.maximum(c, 1e-6), 0.0).astype(np.float32)
    points = np.empty((S, H, W, 3), np.float32)
    for t in range(S):
        p = unproject(np.where(ok[t], z[t], 0.0), Ks[t])
        if not static_camera:
            R = Rotation.from_quat(pose[t, 3:7]).as_matrix()
            p = (p - pose[t, :3]) @ R  # camera t -> world (= first camera): R^T (p - t)
        points[t] = p
    return ClipGeometry(points, conf_out, np.asarray(Ks[0]), metric=False, estimator=name)
