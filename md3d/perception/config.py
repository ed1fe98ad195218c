"""The typed form of conf/perception.yaml's keys (shared with conf/sample.yaml): `PerceptionConfig`.

Built once at the entry point (`perception_command`, or md3d.pipeline.config for sample.py) from the
composed YAML with md3d.utils.typed: a missing or unknown key is an InputError there, and every value comes
from the YAML (the dataclasses hold none).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from md3d.errors import InputError
from md3d.perception.grid_config import GridConfig
from md3d.perception.objects import CLICK_FIELDS
from md3d.perception.scene import SceneEstimate, perceive
from md3d.utils.limits import Limits
from md3d.utils.typed import build_dataclass, flat

CLICK_KEYS = CLICK_FIELDS
GROUPS = ("scene", "segmenter")  # config groups: each option names its own schema (or none)


@dataclass(frozen=True)
class PerceptionConfig:
    """What perception is run with: the image, the clicks, the grid, the input limits and the two
    component groups (`scene`: a conf/scene preset, `segmenter`: a conf/segmenter preset, `_target_` kept)."""

    image: str | None
    object: Any
    target: Any
    gripper: Any
    gripper_xyz: Any
    gripper_height: float | None
    grasp: Any
    box: Any
    object_points: Any
    limits: Limits
    grid: GridConfig
    scene: Mapping[str, Any]
    segmenter: Mapping[str, Any]

    def clicks(self) -> dict[str, Any]:
        """The click entries (object, target, gripper, grasp, gripper_xyz, box, gripper_height, object_points)."""
        return {key: getattr(self, key) for key in CLICK_KEYS}


@dataclass(frozen=True)
class PerceptionCommand:
    """`python -m md3d.perception`: perception's keys and where the outputs go."""

    perception: PerceptionConfig = flat()
    out_dir: str | None  # typed as sample.yaml's (whose schema extends this one); None is refused
    overwrite: bool


def register_schemas() -> None:
    """Hydra's ConfigStore gets `perception_schema` (PerceptionCommand's keys), which conf/perception.yaml
    names first in its defaults list."""
    from md3d.utils.schema import store

    store("perception_schema", PerceptionCommand, groups=GROUPS)



def perception_command(cfg: Any) -> PerceptionCommand:
    """conf/perception.yaml composed, typed (InputError: a missing, unknown or mistyped key)."""
    command = build_dataclass(PerceptionCommand, cfg, "")
    if command.perception.image in (None, "???"):
        raise InputError("image: give the RGB image file, image=IMG")
    if not command.out_dir:
        raise InputError("out_dir: give the output folder, out_dir=DIR")
    return command


def _items(cfg: Any) -> list[tuple[str, Any]]:
    from md3d.utils.typed import plain

    return list(plain(cfg).items())


def clicks_from_config(cfg: Any) -> dict[str, Any]:
    """The click entries of a PerceptionConfig or of a config mapping with those keys."""
    if isinstance(cfg, PerceptionConfig):
        return cfg.clicks()
    data = dict(_items(cfg))
    return {key: data.get(key) for key in CLICK_KEYS}


def perceive_from_config(cfg: PerceptionConfig, image: np.ndarray | None = None) -> SceneEstimate:
    """`perceive` with the config's scene, segmenter, grid and clicks; reads `cfg.image` if no image is given."""
    from md3d.io import read_image

    if image is None:
        image = read_image(cfg.image, cfg.limits)
    return perceive(image, cfg.scene, cfg.clicks(), cfg.grid, cfg.segmenter)
