"""Object segmenters (the `conf/segmenter/` group): a click (and optional box) -> an object mask."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from md3d.perception.plane import Plane
from md3d.perception.pointmap import PointMap
from md3d.perception.segmenters.convexity import ConvexitySegmenter
from md3d.perception.segmenters.geometric import GeometricSegmenter

__all__ = ["Segmenter", "ConvexitySegmenter", "GeometricSegmenter", "SamSegmenter"]


@runtime_checkable
class Segmenter(Protocol):
    """Returns the (H, W) bool mask of the object under `click` = (u, v); raises PerceptionError if none.

    `points` are further prompts (u, v, 1 | 0) that correct the mask: on the object / not on it (perceive
    passes them only when the clicks have `object_points`)."""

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
        points: Sequence[tuple[float, float, int]] | None = None,
    ) -> np.ndarray:
        """Mask of the clicked object; `planes` are the scene's dominant planes (support, walls) if known."""
        ...


def __getattr__(name: str):
    if name == "SamSegmenter":  # imports torch + transformers
        from md3d.perception.segmenters.sam import SamSegmenter

        return SamSegmenter
    raise AttributeError(name)
