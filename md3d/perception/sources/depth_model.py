"""Monocular depth point maps from transformers' AutoModelForDepthEstimation loaded from a local directory.

Metric models (Depth Pro, Depth Anything metric) give metres; Depth Pro also estimates the focal length.
Relative models predict disparity; their output is inverted and flagged as not metric.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from md3d.errors import InputError, PerceptionError
from md3d.perception.camera import IntrinsicsSpec, load_intrinsics
from md3d.perception.pointmap import PointMap
from md3d.perception.weights import checkpoint_dir, from_pretrained, torch_device

HOW = (
    "save a transformers depth model there with save_pretrained (model + image processor), e.g. "
    "apple/DepthPro-hf or depth-anything/Depth-Anything-V2-Metric-Indoor-Small-hf"
)


class DepthModelSource:
    """`scene=depth_model`: depth from a transformers depth-estimation model; K from config, model or FOV."""

    def __init__(
        self,
        model_dir: str | os.PathLike | None,
        device: str = "cpu",
        intrinsics: IntrinsicsSpec | None = None,
        fov_deg: float = 60.0,
    ) -> None:
        self.model_dir = model_dir
        self.device = device
        self.intrinsics = intrinsics
        self.fov_deg = float(fov_deg)
        self._loaded: tuple[Any, Any] | None = None

    def load(self) -> tuple[Any, Any]:
        """(image processor, model), loaded on first use."""
        if self._loaded is None:
            from transformers import AutoImageProcessor, AutoModelForDepthEstimation

            path = checkpoint_dir(self.model_dir, "scene=depth_model", HOW)
            processor = from_pretrained(AutoImageProcessor, path, "scene=depth_model")
            model = from_pretrained(AutoModelForDepthEstimation, path, "scene=depth_model")
            self._loaded = (processor, model.to(torch_device(self.device)).eval())
        return self._loaded

    def __call__(self, image: np.ndarray) -> PointMap:
        """Point map of `image` at its own size."""
        import torch

        processor, model = self.load()
        h, w = image.shape[:2]
        inputs = processor(images=image, return_tensors="pt").to(next(model.parameters()).device)
        with torch.inference_mode():
            outputs = model(**inputs)
        post = processor.post_process_depth_estimation(outputs, target_sizes=[(h, w)])[0]
        pred = post["predicted_depth"].detach().float().cpu().numpy()
        metric = getattr(model.config, "depth_estimation_type", "metric") != "relative"
        if not metric:  # disparity up to scale and shift: invert what is positive
            pred = np.where(pred > 1e-6, 1.0 / np.maximum(pred, 1e-6), 0.0)
            pred = pred / max(float(np.median(pred[pred > 0])) if (pred > 0).any() else 1.0, 1e-12)
        if not np.isfinite(pred).any() or not (pred > 0).any():
            raise PerceptionError("scene=depth_model: the model predicted no positive depth for this image")
        K = self._intrinsics((h, w), post.get("focal_length"))
        return PointMap.from_depth(pred, K, metric=metric)

    def _intrinsics(self, image_hw: tuple[int, int], focal: Any) -> np.ndarray:
        h, w = image_hw
        if self.intrinsics is not None:
            return load_intrinsics(self.intrinsics, image_size=image_hw)
        if focal is not None:
            f = float(np.asarray(focal.detach().cpu() if hasattr(focal, "detach") else focal).reshape(-1)[0])
        else:
            if not 0 < self.fov_deg < 180:
                raise InputError(f"scene.fov_deg: expected a field of view in (0, 180) degrees, got {self.fov_deg}")
            f = (w / 2.0) / np.tan(np.deg2rad(self.fov_deg) / 2.0)
        return load_intrinsics([f, f, (w - 1) / 2.0, (h - 1) / 2.0])
