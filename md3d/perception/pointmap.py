"""The point-map protocol every scene source follows: image -> camera-frame points, confidence, intrinsics."""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from md3d.errors import InputError
from md3d.geometry import as_intrinsics, unproject


@dataclass
class PointMap:
    """Camera-frame points (H, W, 3), per-pixel confidence (H, W; 0 = no point) and intrinsics K (3, 3)."""

    points: np.ndarray
    confidence: np.ndarray
    K: np.ndarray
    metric: bool = True

    @property
    def shape(self) -> tuple[int, int]:
        """Image size (H, W)."""
        return self.points.shape[:2]

    @property
    def depth(self) -> np.ndarray:
        """Depth z (H, W), 0 where there is no valid point."""
        return np.where(self.valid, self.points[..., 2], 0.0).astype(np.float32)

    @property
    def valid(self) -> np.ndarray:
        """Pixels holding a usable point: positive confidence, finite coordinates, in front of the camera."""
        x, y, z = self.points[..., 0], self.points[..., 1], self.points[..., 2]
        with np.errstate(invalid="ignore"):
            return (self.confidence > 0) & (z > 0) & np.isfinite(x + y + z)  # NaN/inf anywhere -> False

    @classmethod
    def from_depth(
        cls, depth: np.ndarray, K: object, confidence: np.ndarray | None = None, metric: bool = True
    ) -> PointMap:
        """Unproject a depth map (metres or up to scale) with intrinsics K; zero/NaN depth means no point."""
        depth = np.asarray(depth, dtype=np.float32)
        if depth.ndim != 2:
            raise InputError(f"depth: expected a 2D (H, W) map, got shape {depth.shape}")
        ok = np.isfinite(depth) & (depth > 0)
        if not ok.any():
            raise InputError("depth: every pixel is zero, negative or NaN; no point to reconstruct")
        K = as_intrinsics(K)
        points = unproject(np.where(ok, depth, 0.0), K).astype(np.float32)
        conf = ok.astype(np.float32) if confidence is None else np.where(ok, confidence, 0.0).astype(np.float32)
        return cls(points=points, confidence=conf, K=K, metric=metric)

    def check_image(self, image: np.ndarray) -> None:
        """Raise InputError unless `image` has this point map's size."""
        if tuple(image.shape[:2]) != tuple(self.shape):
            raise InputError(
                f"image is {image.shape[1]}x{image.shape[0]} but the depth/point map is "
                f"{self.shape[1]}x{self.shape[0]} (W x H); they must match"
            )


@runtime_checkable
class PointMapSource(Protocol):
    """Anything that turns an RGB image (uint8 H, W, 3) into a PointMap of the same size."""

    def __call__(self, image: np.ndarray) -> PointMap:
        """Return the point map for `image`."""
        ...


def build(cfg: Any, what: str) -> Any:
    """Build an object from a `_target_` config (dict or DictConfig); objects without a config pass through.

    Unlike hydra.utils.instantiate this accepts numpy arrays among the arguments (e.g. a synthetic depth map).
    """
    if cfg is None:
        raise InputError(f"{what}: no config given")
    if not isinstance(cfg, Mapping) and not _is_dictconfig(cfg):
        return cfg
    if _is_dictconfig(cfg):
        from omegaconf import OmegaConf
        from omegaconf.errors import MissingMandatoryValue

        try:
            cfg = OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
        except MissingMandatoryValue as exc:
            key = str(getattr(exc, "full_key", "") or "value")
            name = key if key.startswith(f"{what}.") else f"{what}.{key}"
            raise InputError(f"{name}: required; set it on the command line ({name}=...)") from exc
    kwargs = dict(cfg)
    target = kwargs.pop("_target_", None)
    if not target:
        raise InputError(f"{what}: config has no _target_ (choose one of the conf/{what}/ presets)")
    kwargs.pop("_convert_", None)
    module_name, _, attr = str(target).rpartition(".")
    try:
        factory = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise InputError(f"{what}: cannot import _target_ {target} ({exc})") from exc
    return factory(**kwargs)


def _is_dictconfig(cfg: Any) -> bool:
    try:
        from omegaconf import DictConfig
    except ImportError:  # pragma: no cover - omegaconf is a dependency
        return False
    return isinstance(cfg, DictConfig)
