"""Object segmenters (the `conf/segmenter/` group): a click (and optional box) -> an object mask."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from md3d.perception.plane import Plane
from md3d.perception.pointmap import PointMap
from md3d.perception.segmenters.convexity import ConvexitySegmenter
from md3d.perception.segmenters.geometric import GeometricSegmenter

__all__ = ["Segmenter", "ConvexitySegmenter", "GeometricSegmenter", "SamSegmenter"]


@runtime_checkable
class Segmenter(Protocol):
    """Returns the (H, W) bool mask of the object under `click` = (u, v); raises PerceptionError if none."""

    def __call__(
        self,
        image: np.ndarray,
        click: tuple[float, float],
        *,
        pointmap: PointMap,
        valid: np.ndarray,
        plane: Plane,
        voxel_size: float,
        box: tuple[float, float, float, float] | None = None,
        planes: list[Plane] | None = None,
    ) -> np.ndarray:
        """Mask of the clicked object; `planes` are the scene's dominant planes (support, walls) if known."""
        ...


def __getattr__(name: str):
    if name == "SamSegmenter":  # imports torch + transformers
        from md3d.perception.segmenters.sam import SamSegmenter

        return SamSegmenter
    raise AttributeError(name)
