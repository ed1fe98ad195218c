"""Point maps from exact rendered depth (the synthetic world), given as arrays or files."""

from __future__ import annotations

import os

import numpy as np

from md3d.errors import InputError
from md3d.perception.camera import IntrinsicsSpec, load_depth, load_intrinsics
from md3d.perception.pointmap import PointMap


class SyntheticSource:
    """`scene=synthetic`: exact depth in metres + K from the caller; with neither, the data part's demo scene."""

    def __init__(
        self, depth: str | os.PathLike | np.ndarray | None = None, K: IntrinsicsSpec | None = None
    ) -> None:
        self.depth = depth
        self.K = K

    def __call__(self, image: np.ndarray) -> PointMap:
        """Point map for `image` from the exact depth (confidence 1 wherever depth > 0)."""
        depth, K = self.depth, self.K
        if depth is None and K is None:
            depth, K = _demo_depth_and_K()
        if depth is None or K is None:
            raise InputError("scene=synthetic: give both depth (array or .npy in metres) and K")
        depth = load_depth(depth, depth_scale=1.0)
        pm = PointMap.from_depth(depth, load_intrinsics(K, image_size=depth.shape), metric=True)
        pm.check_image(image)
        return pm


def _demo_depth_and_K() -> tuple[np.ndarray, np.ndarray]:
    try:
        from md3d.data.synthetic.world import demo_scene
    except ImportError as exc:
        raise InputError("scene=synthetic: no depth/K given and md3d.data.synthetic.world is unavailable") from exc
    demo = demo_scene()
    return np.asarray(demo.depth, dtype=np.float32), np.asarray(demo.K, dtype=np.float64)
