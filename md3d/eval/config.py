"""The typed configuration of evaluate.py (conf/evaluate.yaml): `EvaluateConfig`, built once at the boundary.

Like md3d.pipeline.config, the dataclasses declare the keys and their types but hold no values (the YAML is
the only source), and they are Hydra's schema too (`register_schemas`), so a mistyped value fails while
Hydra composes and a missing or unknown key is one InputError when the config is built.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from md3d.errors import InputError
from md3d.utils.typed import build_dataclass, require_one_of

AGAINST = ("reference", "plan")
FORMATS = ("auto", "videos", "shards")


@dataclass(frozen=True)
class FVDSettings:
    """FVD's I3D network (`i3d`: a TorchScript file; None: FVD skipped unless `required`)."""

    i3d: str | None
    required: bool
    device: str
    batch_size: int

    def __post_init__(self) -> None:
        if isinstance(self.batch_size, bool) or not isinstance(self.batch_size, int) or self.batch_size < 1:
            raise InputError(f"fvd.batch_size: expected an integer >= 1, got {self.batch_size!r}")


@dataclass(frozen=True)
class EvaluateConfig:
    """conf/evaluate.yaml, typed: what is evaluated against what, the metrics' settings and the output."""

    generated: Any  # a folder, a list of folders or {method: folder} (md3d.eval.pipeline.method_sources)
    reference: str
    split: Any  # None, a split name or a list of episode keys
    generated_format: str
    against: str
    include_reference: bool
    max_episodes: int | None
    psnr_cap_db: float
    progress: bool
    fvd: FVDSettings
    tracker: Mapping[str, Any]  # a conf/tracker preset (`_target_` kept: md3d's own file)
    out_dir: str
    overwrite: bool
    allow_partial: bool
    min_frames: int

    def __post_init__(self) -> None:
        require_one_of("against", self.against, AGAINST)
        require_one_of("generated_format", self.generated_format, FORMATS)
        if isinstance(self.min_frames, bool) or not isinstance(self.min_frames, int) or self.min_frames < 1:
            raise InputError(f"min_frames: expected an integer >= 1, got {self.min_frames!r}")


def evaluate_config(cfg: Any) -> EvaluateConfig:
    """conf/evaluate.yaml composed (a DictConfig or a mapping of its keys), typed; InputError names a missing,
    unknown or refused key."""
    config = build_dataclass(EvaluateConfig, cfg, "")
    for key in ("generated", "reference"):
        if getattr(config, key) in (None, "???"):
            raise InputError(f"{key}: required ({key}=...)")
    return config


def register_schemas() -> None:
    """Hydra's ConfigStore gets `evaluate_schema`, which conf/evaluate.yaml names first in its defaults list."""
    from md3d.utils.schema import store

    store("evaluate_schema", EvaluateConfig, groups=("tracker",))
