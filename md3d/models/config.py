"""Typed backbone configs: `conf/backbone/*.yaml` validated once into dataclasses (unknown or missing keys fail).

The YAML is the single source of every value: the dataclasses declare the keys and their types but no
defaults, so a key cannot have two defaults that disagree. Exports of an older format get the values
their model was trained with filled in by `upgrade_export_config` before validation.
"""

from __future__ import annotations

import copy
import typing
from dataclasses import dataclass
from typing import Any

from md3d.errors import InputError
from md3d.latent_edit import GripperLatentConfig, ObjectLatentConfig
from md3d.utils.typed import build_dataclass

CONDITIONS = ("edited", "first_frame")
TRAIN_MODES = ("full", "temporal", "lora")


def _positive(path: str, value: Any, integer: bool = False) -> Any:
    kind = int if integer else float
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0 or (integer and value != int(value)):
        raise InputError(f"{path} must be a positive {'integer' if integer else 'number'}, got {value!r}")
    return kind(value)


@dataclass
class SamplingConfig:
    """Denoising at inference: steps, guidance and the fps of the micro-conditioning (None: the training fps)."""

    num_inference_steps: int
    guidance_scale: float
    fps: float | None

    def __post_init__(self) -> None:
        self.num_inference_steps = _positive("backbone.sampling.num_inference_steps", self.num_inference_steps, True)
        self.guidance_scale = float(self.guidance_scale)
        self.fps = None if self.fps is None else _positive("backbone.sampling.fps", self.fps)


@dataclass
class SVDSamplingConfig(SamplingConfig):
    """SVD's per-frame guidance ramps from min_guidance_scale to guidance_scale."""

    min_guidance_scale: float


@dataclass
class CogVideoXSamplingConfig(SamplingConfig):
    """CogVideoX's sampler: dpm (CogVideoXDPMScheduler, the pipeline's default) or ddim."""

    sampler: str

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.sampler not in ("dpm", "ddim"):
            raise InputError(f"backbone.sampling.sampler must be dpm or ddim, got {self.sampler!r}")


@dataclass
class TrainConfig:
    """What trains and how: mode full | temporal | lora, AdamW, warm-up, EMA, condition dropout."""

    mode: str
    lora_rank: int
    lora_alpha: int | None
    lora_targets: list[str]
    lr: float
    betas: list[float]
    weight_decay: float
    eps: float
    warmup_steps: int
    ema_decay: float | None
    cond_dropout: float
    gradient_checkpointing: bool
    region_weight: float
    cache_latents: bool
    cache_text: bool = False  # instruction embeddings by text; the text encoder leaves the GPU once they cover
    #                           the training and validation instructions (CogVideoX's T5)
    offload_vae_decoder: bool = False  # the VAE decoder waits on the CPU while training and comes to the GPU only
    #                                    while validation videos decode (the encoder stays: every step uses it)

    def __post_init__(self) -> None:
        if self.mode not in TRAIN_MODES:
            raise InputError(f"backbone.train.mode must be full, temporal or lora, got {self.mode!r}")
        if not 0.0 <= float(self.cond_dropout) < 1.0:
            raise InputError(f"backbone.train.cond_dropout must be in [0, 1), got {self.cond_dropout}")
        if self.ema_decay is not None and not 0.0 < float(self.ema_decay) < 1.0:
            raise InputError(f"backbone.train.ema_decay must be in (0, 1) or null, got {self.ema_decay}")
        self.lr, self.weight_decay, self.eps = float(self.lr), float(self.weight_decay), float(self.eps)
        self.cond_dropout = float(self.cond_dropout)
        self.region_weight = _positive("backbone.train.region_weight", self.region_weight)
        self.cache_latents = bool(self.cache_latents)
        self.cache_text = bool(self.cache_text)
        self.offload_vae_decoder = bool(self.offload_vae_decoder)
        self.betas = [float(b) for b in self.betas]
        self.lora_targets = list(self.lora_targets)


@dataclass
class ValConfig:
    """Validation videos: how many from the first batch, with how many denoising steps."""

    num_videos: int
    num_inference_steps: int


@dataclass
class EDMConfig:
    """SVD's training noise levels: log sigma ~ N(p_mean, p_std^2)."""

    p_mean: float
    p_std: float


@dataclass
class ImageNoiseConfig:
    """CogVideoX I2V fine-tuning's image-latent noise: latent + sigma * N(0, 1), log sigma ~ N(p_mean, p_std^2)."""

    p_mean: float
    p_std: float


@dataclass
class BackboneConfig:
    """The keys every backbone has (conf/backbone/<name>.yaml)."""

    name: str
    pretrained: str | None
    tiny: dict | None
    seed: int
    condition: str
    height: int
    width: int
    num_frames: int
    frozen_dtype: str | None
    scheduler: dict
    sampling: SamplingConfig
    gripper_latent: GripperLatentConfig
    object_latent: ObjectLatentConfig
    train: TrainConfig
    val: ValConfig

    def __post_init__(self) -> None:
        if self.condition not in CONDITIONS:
            raise InputError(f"backbone.condition must be edited or first_frame, got {self.condition!r}")
        for key in ("height", "width", "num_frames"):
            setattr(self, key, _positive(f"backbone.{key}", getattr(self, key), integer=True))
        if self.frozen_dtype is not None:
            import torch

            if not isinstance(getattr(torch, str(self.frozen_dtype), None), torch.dtype):
                raise InputError(f"backbone.frozen_dtype must be a torch dtype name (bfloat16, float16) or null, "
                                 f"got {self.frozen_dtype}")


@dataclass
class SVDConfig(BackboneConfig):
    """Stable Video Diffusion's extra keys (conf/backbone/svd.yaml)."""

    sampling: SVDSamplingConfig
    motion_bucket_id: int
    noise_aug_strength: float
    text_conditioning: bool
    clip_resize: str
    vae_chunk: int
    decode_chunk: int | None
    edm: EDMConfig

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.clip_resize not in ("pipeline", "bicubic"):
            raise InputError(f"backbone.clip_resize must be pipeline or bicubic, got {self.clip_resize!r}")
        self.vae_chunk = _positive("backbone.vae_chunk", self.vae_chunk, integer=True)
        if self.decode_chunk is not None:
            self.decode_chunk = _positive("backbone.decode_chunk", self.decode_chunk, integer=True)


@dataclass
class CogVideoXConfig(BackboneConfig):
    """CogVideoX's extra keys (conf/backbone/cogvideox.yaml)."""

    sampling: CogVideoXSamplingConfig
    max_sequence_length: int | None
    vae_tiling: bool
    image_noise: ImageNoiseConfig | None


CONFIG_CLASSES: dict[str, type[BackboneConfig]] = {"svd": SVDConfig, "cogvideox": CogVideoXConfig}


def register_schemas() -> None:
    """Hydra's ConfigStore gets `schema/backbone/svd` and `schema/backbone/cogvideox` (each conf/backbone/ file
    extends one through its defaults list) and the planner and velocity groups' schemas."""
    from md3d.planning.config import register_schemas as register_planning
    from md3d.utils.schema import store

    for name, cls in CONFIG_CLASSES.items():
        store(name, cls, "schema/backbone")
    register_planning()


def backbone_config(cfg: Any) -> BackboneConfig:
    """Validate a plain backbone dict into its typed config (SVDConfig or CogVideoXConfig)."""
    if not isinstance(cfg, typing.Mapping):
        raise InputError(f"backbone config: expected a mapping, got {type(cfg).__name__}")
    name = cfg.get("name")
    if name not in CONFIG_CLASSES:
        raise InputError(f"backbone.name must be svd or cogvideox, got {name!r}")
    return build_dataclass(CONFIG_CLASSES[name], dict(cfg), "backbone")


# Values that exports of format version 1 were trained and sampled with, for keys added in version 2.
_V1_DEFAULTS: dict[str, dict[str, Any]] = {
    "common": {"condition": "edited", "gripper_latent": {"bias_units": "absolute"}, "train": {"eps": 1e-8}},
    "svd": {"clip_resize": "bicubic", "decode_chunk": 14, "vae_chunk": 16, "sampling": {"fps": 5.0}},
    "cogvideox": {"image_noise": None, "max_sequence_length": None, "vae_tiling": False,
                  "sampling": {"fps": 5.0, "sampler": "dpm"}},
}
_V1_DROPPED = ("fps_default",)
# Keys added in version 3, as every earlier export was trained: the paper's condition and plain EDM loss.
_V3_DEFAULTS: dict[str, Any] = {"object_latent": {"source": "keep"},
                                "train": {"region_weight": 1.0, "cache_latents": False}}


def _fill(target: dict, defaults: dict) -> None:
    for key, value in defaults.items():
        if isinstance(value, dict) and isinstance(target.get(key), dict):
            _fill(target[key], value)
        else:
            target.setdefault(key, copy.deepcopy(value))


def upgrade_export_config(cfg: dict, version: int) -> dict:
    """The config of an export written by format `version`, with the keys later versions added set to
    what that model used (version 1: absolute gripper biases, bicubic CLIP resize, no image-latent noise,
    the old code defaults where the YAML had no key; before version 3: the object kept at its start
    cells, unweighted loss, no latent cache)."""
    out = copy.deepcopy(cfg)
    if version < 2:
        for key in _V1_DROPPED:
            out.pop(key, None)
        _fill(out, _V1_DEFAULTS["common"])
        _fill(out, _V1_DEFAULTS.get(str(out.get("name")), {}))
    if version < 3:
        _fill(out, _V3_DEFAULTS)
    return out
