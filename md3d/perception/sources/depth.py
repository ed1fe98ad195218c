"""Point maps from a measured depth map (an RGB-D camera's 16-bit PNG or a .npy in metres) and intrinsics."""

from __future__ import annotations

import os

import numpy as np

from md3d.perception.camera import IntrinsicsSpec, load_depth, load_intrinsics
from md3d.perception.pointmap import PointMap


class DepthSource:
    """`scene=depth`: unproject a depth file with known intrinsics (metric, confidence 1 where depth > 0)."""

    def __init__(
        self,
        depth: str | os.PathLike | np.ndarray,
        intrinsics: IntrinsicsSpec,
        depth_scale: float = 1000.0,
    ) -> None:
        self.depth = depth
        self.intrinsics = intrinsics
        self.depth_scale = depth_scale

    def __call__(self, image: np.ndarray) -> PointMap:
        """Point map for `image`; raises InputError on size mismatch, empty depth or bad intrinsics."""
        depth = load_depth(self.depth, self.depth_scale)
        K = load_intrinsics(self.intrinsics, image_size=depth.shape)
        pm = PointMap.from_depth(depth, K, metric=True)
        pm.check_image(image)
        return pm
