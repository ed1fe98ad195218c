"""Running perception from the Hydra keys of conf/perception.yaml (shared with conf/sample.yaml)."""

from __future__ import annotations

from typing import Any

import numpy as np

from md3d.perception.objects import CLICK_FIELDS
from md3d.perception.scene import SceneEstimate, perceive

CLICK_KEYS = CLICK_FIELDS


def clicks_from_config(cfg: Any) -> dict[str, Any]:
    """The click entries (object, target, gripper, grasp, gripper_xyz, box, gripper_height) of a config."""
    from omegaconf import DictConfig, ListConfig, OmegaConf

    out: dict[str, Any] = {}
    for key in CLICK_KEYS:
        value = cfg.get(key) if hasattr(cfg, "get") else getattr(cfg, key, None)
        if isinstance(value, (DictConfig, ListConfig)):
            value = OmegaConf.to_container(value, resolve=True)
        out[key] = value
    return out


def perceive_from_config(cfg: Any, image: np.ndarray | None = None) -> SceneEstimate:
    """`perceive` with the config's scene, segmenter, grid and clicks; reads `cfg.image` if no image is given."""
    from md3d.io import read_image

    if image is None:
        image = read_image(cfg.image)
    return perceive(image, cfg.scene, clicks_from_config(cfg), cfg.get("grid"), cfg.get("segmenter"))
