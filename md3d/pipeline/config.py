"""The typed run configuration of sample.py, the batch jobs and the app: `SampleConfig`.

Built once at the boundary (`sample_config`) from conf/sample.yaml as composed (sample.py's Hydra main, the
app's composition, a jobs line laid over the batch's config); after it no stage reads the raw config. The
dataclasses declare the keys and their types but no values: a missing or unknown key is one InputError
(`error: ...`, exit 2), and the YAML stays the only place a value is written (tests/pipeline/test_config.py
checks that the field sets are the YAML's key sets). The same dataclasses are Hydra's schema
(`register_schemas`): sample.yaml composes against it, so a mistyped value fails while Hydra composes.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from md3d.errors import InputError
from md3d.models.config import BackboneConfig, backbone_config
from md3d.perception.config import PerceptionConfig
from md3d.pipeline.framing import FRAME_FITS
from md3d.pipeline.output_keys import BatchSettings, OutputConfig
from md3d.planning import PlannerConfig, make_config
from md3d.utils.typed import as_mapping, build_dataclass, flat, plain, require_one_of

GROUNDINGS = ("words", "qwen", "none")


@dataclass(frozen=True)
class RunSettings:
    """The run's own keys: instruction and grounding, weights, frames and sampling, gripper size, device."""

    prompt: str | None
    grounding: str
    grounding_model: str | None
    trajectory: str | None
    ckpt: str | None
    demo_ckpt: str | None
    num_frames: int | None
    num_inference_steps: int | None
    guidance_scale: float | None
    frame_fit: str
    gripper_radius: float
    nominal_depth: float
    seed: int
    device: str
    dtype: str
    cpu_offload: bool

    def __post_init__(self) -> None:
        require_one_of("frame_fit", self.frame_fit, FRAME_FITS)
        require_one_of("grounding", self.grounding, GROUNDINGS)
        for key in ("gripper_radius", "nominal_depth"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise InputError(f"{key}: expected a positive number, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise InputError(f"seed: expected an integer, got {self.seed!r}")


@dataclass(frozen=True)
class SampleConfig:
    """conf/sample.yaml, typed: perception's keys, the planner and velocity groups (as one PlannerConfig),
    the backbone (SVDConfig / CogVideoXConfig), the output, the run's keys and the batch keys."""

    perception: PerceptionConfig = flat()
    planner: Mapping[str, Any]  # conf/planner/<name>.yaml
    velocity: Mapping[str, Any]  # conf/velocity/<name>.yaml
    backbone: BackboneConfig
    output: OutputConfig = flat()
    run: RunSettings = flat()
    batch: BatchSettings = flat()

    @functools.cached_property
    def plan(self) -> PlannerConfig:
        """The planner's settings (md3d.planning.make_config of the planner and velocity groups), built once:
        validation, the app's budget and the plan stage all read it."""
        return make_config(self.planner, self.velocity)

    @property
    def backbone_dict(self) -> dict[str, Any]:
        """The backbone as the plain mapping the loader (md3d.models.load_backbone) takes."""
        return dataclasses.asdict(self.backbone)

    def replace(self, **changes: Any) -> SampleConfig:
        """A copy with top-level keys of sample.yaml changed (`out_dir=...`, `scene={...}`), validated again."""
        return sample_config({**as_mapping(self), **changes})

    def to_mapping(self) -> dict[str, Any]:
        """The config as sample.yaml's mapping (what a run folder's config.yaml records)."""
        return as_mapping(self)

    def to_yaml(self) -> str:
        """The run's config as YAML (a run folder's config.yaml)."""
        import yaml

        return yaml.safe_dump(_yaml_safe(self.to_mapping()), sort_keys=False)


def _yaml_safe(value: Any) -> Any:
    """Plain YAML types only (a demo's numpy arrays are written as lists)."""
    import numpy as np

    if isinstance(value, Mapping):
        return {str(k): _yaml_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_yaml_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def register_schemas() -> None:
    """Hydra's ConfigStore gets every schema conf/sample.yaml composes against: `sample_schema` (named first in
    its defaults list), perception's, the backbones', the planners' and the velocity profiles'."""
    from md3d.models.config import register_schemas as register_models
    from md3d.perception.config import GROUPS, PerceptionCommand
    from md3d.perception.config import register_schemas as register_perception
    from md3d.utils.schema import schema_of, store

    register_perception()
    register_models()
    # It extends perception's: sample.yaml composes perception.yaml (against that schema) first.
    store("sample_schema", SampleConfig, groups=(*GROUPS, "planner", "velocity", "backbone"),
          base=schema_of(PerceptionCommand, groups=GROUPS))


def sample_config(cfg: Any) -> SampleConfig:
    """The typed run configuration of a composed conf/sample.yaml (a DictConfig or a mapping of the same
    keys); InputError names a missing, unknown or mistyped key. The planner, velocity and backbone groups are
    validated here too, so a bad setting fails before any work."""
    data = dict(plain(cfg))
    if isinstance(data.get("backbone"), Mapping):
        data["backbone"] = backbone_config(dict(data["backbone"]))
    config = build_dataclass(SampleConfig, data, "")
    config.plan  # noqa: B018 - validates the planner and velocity groups now
    return config
