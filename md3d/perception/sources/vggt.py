"""VGGT point maps (the paper's source): depth head unprojected with intrinsics decoded from the pose encoding.

Only the network comes from the optional `vggt` package; preprocessing to the model resolution, decoding the
pose encoding, resizing back to the input image, unprojection and confidence filtering are md3d's own code.
VGGT is up to scale: the point map it gives is not in metres (`PointMap.metric` is False).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from md3d.errors import CheckpointError, PerceptionError
from md3d.geometry import scale_intrinsics
from md3d.perception.pointmap import PointMap
from md3d.perception.weights import checkpoint_dir, torch_device

INSTALL_HINT = (
    "install VGGT with `pip install git+https://github.com/facebookresearch/vggt` and put its weights "
    "(facebook/VGGT-1B from the Hugging Face hub: config.json + model.safetensors, or a model.pt state dict) "
    "in the directory given as scene.checkpoint"
)
PATCH = 14


def model_size(image_hw: tuple[int, int], resolution: int = 518) -> tuple[int, int]:
    """Model input (h, w): the longest side `resolution`, the other scaled and rounded to a multiple of 14."""
    h, w = image_hw
    if w >= h:
        return max(PATCH, int(round(h * resolution / w / PATCH)) * PATCH), resolution
    return resolution, max(PATCH, int(round(w * resolution / h / PATCH)) * PATCH)


def preprocess(image: np.ndarray, resolution: int = 518) -> Any:
    """uint8 (H, W, 3) -> float tensor (1, 3, h, w) in [0, 1] at the model resolution (VGGT's input)."""
    import torch
    import torch.nn.functional as F

    x = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1)[None].float() / 255.0
    h, w = model_size(image.shape[:2], resolution)
    return F.interpolate(x, size=(h, w), mode="bilinear", align_corners=False, antialias=True).clamp(0, 1)


def intrinsics_from_pose_encoding(pose_enc: np.ndarray, image_hw: tuple[int, int]) -> np.ndarray:
    """K (..., 3, 3) from VGGT's pose encoding [T (3), quaternion (4), fov_h, fov_w] at image size (h, w).

    focal = (size / 2) / tan(fov / 2); the principal point is the image centre, as VGGT assumes.
    """
    enc = np.asarray(pose_enc, dtype=np.float64)
    if enc.shape[-1] != 9:
        raise PerceptionError(f"VGGT pose encoding: expected 9 values per frame, got shape {enc.shape}")
    h, w = image_hw
    fov_h, fov_w = enc[..., 7], enc[..., 8]
    if not (np.all(fov_h > 0) and np.all(fov_w > 0) and np.all(fov_h < np.pi) and np.all(fov_w < np.pi)):
        raise PerceptionError(f"VGGT pose encoding: field of view out of (0, pi): {fov_h}, {fov_w}")
    K = np.zeros(enc.shape[:-1] + (3, 3))
    K[..., 0, 0] = (w / 2.0) / np.tan(fov_w / 2.0)
    K[..., 1, 1] = (h / 2.0) / np.tan(fov_h / 2.0)
    K[..., 0, 2] = w / 2.0
    K[..., 1, 2] = h / 2.0
    K[..., 2, 2] = 1.0
    return K


def outputs_to_pointmap(
    outputs: Mapping[str, Any],
    image_hw: tuple[int, int],
    conf_percentile: float = 20.0,
    min_confidence: float = 1.0,
) -> PointMap:
    """Turn VGGT outputs {depth (B,S,h,w,1), depth_conf (B,S,h,w), pose_enc (B,S,9)} for one image into a
    PointMap at the input size (H, W): depth and confidence resized, K decoded and rescaled, low confidence
    (below `min_confidence` or the `conf_percentile` percentile) set to 0."""
    import torch
    import torch.nn.functional as F

    missing = [k for k in ("depth", "depth_conf", "pose_enc") if k not in outputs]
    if missing:
        raise PerceptionError(f"VGGT outputs lack {missing}")
    depth = torch.as_tensor(outputs["depth"]).detach().float().cpu()
    conf = torch.as_tensor(outputs["depth_conf"]).detach().float().cpu()
    pose = torch.as_tensor(outputs["pose_enc"]).detach().double().cpu()
    if depth.ndim != 5 or depth.shape[-1] != 1 or conf.shape != depth.shape[:-1] or pose.shape[:2] != depth.shape[:2]:
        raise PerceptionError(
            f"VGGT outputs have unexpected shapes: depth {tuple(depth.shape)}, depth_conf {tuple(conf.shape)}, "
            f"pose_enc {tuple(pose.shape)}"
        )
    h, w = depth.shape[2:4]
    H, W = image_hw
    planes = torch.stack([depth[0, 0, ..., 0], conf[0, 0]])[None]  # (1, 2, h, w): the first frame
    up = F.interpolate(planes, size=(H, W), mode="bilinear", align_corners=False)[0].numpy()
    K = scale_intrinsics(intrinsics_from_pose_encoding(pose[0, 0].numpy(), (h, w)), W / w, H / h)
    z, c = up[0], up[1]
    ok = np.isfinite(z) & (z > 0) & np.isfinite(c)
    if not ok.any():
        raise PerceptionError("VGGT predicted no positive depth for this image")
    threshold = max(float(min_confidence), float(np.percentile(c[ok], conf_percentile)) if conf_percentile > 0 else 0.0)
    c = np.where(ok & (c >= threshold), np.maximum(c, 1e-6), 0.0)
    return PointMap.from_depth(np.where(ok, z, 0.0), K, confidence=c, metric=False)


class VGGTSource:
    """`scene=vggt`: VGGT's depth head for one image (up to scale), loaded lazily from `checkpoint`.

    `model` may be any torch module with VGGT's call signature and outputs (used by tests and for users who
    built VGGT themselves).
    """

    def __init__(
        self,
        checkpoint: str | os.PathLike | None = None,
        device: str = "cpu",
        resolution: int = 518,
        conf_percentile: float = 20.0,
        min_confidence: float = 1.0,
        model: Any = None,
    ) -> None:
        self.checkpoint = checkpoint
        self.device = device
        self.resolution = int(resolution)
        self.conf_percentile = float(conf_percentile)
        self.min_confidence = float(min_confidence)
        self._model = model

    def load(self) -> Any:
        """The VGGT network, loaded on first use; CheckpointError says how to install it or where weights go."""
        if self._model is None:
            self._model = load_vggt(self.checkpoint, self.device)
        return self._model

    def __call__(self, image: np.ndarray) -> PointMap:
        """Point map of `image` at its own size."""
        import torch

        model = self.load()
        try:
            device = next(model.parameters()).device
        except (StopIteration, AttributeError):
            device = torch.device("cpu")
        x = preprocess(image, self.resolution).to(device)
        with torch.inference_mode():
            outputs = model(x)
        return outputs_to_pointmap(outputs, image.shape[:2], self.conf_percentile, self.min_confidence)


def load_vggt(checkpoint: str | os.PathLike | None, device: str = "cpu") -> Any:
    """VGGT from a local directory (Hugging Face layout or model.pt), in eval mode on `device`."""
    path = checkpoint_dir(checkpoint, "scene=vggt", INSTALL_HINT)
    try:
        from vggt.models.vggt import VGGT
    except ImportError as exc:
        raise CheckpointError(f"scene=vggt: the `vggt` package is not installed; {INSTALL_HINT}") from exc
    if (path / "model.pt").is_file() and not (path / "config.json").is_file():
        import torch

        model = VGGT()
        try:
            model.load_state_dict(torch.load(path / "model.pt", map_location="cpu", weights_only=True))
        except (RuntimeError, OSError) as exc:
            raise CheckpointError(f"scene=vggt: cannot load {path / 'model.pt'} ({str(exc).splitlines()[0]})") from exc
    elif (path / "config.json").is_file():
        try:
            model = VGGT.from_pretrained(str(path))
        except (OSError, ValueError, RuntimeError) as exc:
            raise CheckpointError(f"scene=vggt: cannot load {path} ({str(exc).splitlines()[0]})") from exc
    else:
        raise CheckpointError(f"scene=vggt: {path} holds neither config.json + weights nor model.pt; {INSTALL_HINT}")
    return model.to(torch_device(device)).eval()
