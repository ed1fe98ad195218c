"""The shared LightningModule of every backbone: training loop, validation, optimisers, EMA, export, generation.

A backbone subclass supplies the model-specific steps (components, VAE encode/decode, the context,
temporal alignment of the edited latent, the diffusion loss and the sampling loop); everything else,
including building the condition through `md3d.latent_edit`, lives here once.
"""

from __future__ import annotations

import contextlib
import copy
import json
import logging
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import lightning as L
import numpy as np
import torch
import torch.nn.functional as F

from md3d.data.episodes.schema import key_source
from md3d.errors import CheckpointError, DataError, InputError
from md3d.latent_edit import (
    LatentVectors,
    TrajectoryCondition,
    build_edited_latent,
    condition_masks,
    latent_vectors,
    trajectory_masks,
)
from md3d.models.components import build_tiny, load_components, save_components
from md3d.models.config import BackboneConfig, backbone_config
from md3d.models.ema import EMA
from md3d.models.latent_cache import LatentDistCache
from md3d.utils.plain import to_plain

log = logging.getLogger(__name__)

EXPORT_FORMAT = "md3d-export"
EXPORT_VERSION = 3  # 2: model_index.json, a `sampling` block, gripper bias units, CLIP resize, image noise;
#                      3: object_latent (start cells kept or erased), train.region_weight, train.cache_latents
EXPORT_META = "md3d.json"
# Prefixes that FSDP and activation checkpointing add to parameter names.
WRAPPER_PREFIXES = ("_fsdp_wrapped_module.", "_checkpoint_wrapped_module.")
ProgressFn = Callable[[int, int], None]


def clean_name(name: str) -> str:
    """A parameter name without the wrapper prefixes FSDP / checkpoint wrappers insert at any depth."""
    for prefix in WRAPPER_PREFIXES:
        name = name.replace(prefix, "")
    return name


def denoising_progress(progress: ProgressFn | None, total: int) -> tuple[ProgressFn, Callable[[], None]]:
    """`(step_done, close)`: calls `progress(done, total)` after each step, or a tqdm bar on stderr when None."""
    if progress is not None:
        return progress, lambda: None
    import sys

    from tqdm.auto import tqdm

    bar = tqdm(total=total, desc="denoising", unit="step", file=sys.stderr, leave=False)

    def step(done: int, _total: int) -> None:
        bar.update(done - bar.n)

    return step, bar.close


@dataclass
class GenerationResult:
    """A generated video: frames uint8 (T, H, W, 3), painted regions (T, h, w) uint8, timings in seconds."""

    frames: np.ndarray
    condition_masks: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)


def to_uint8(video: torch.Tensor) -> np.ndarray:
    """(..., 3, H, W) floats in [-1, 1] -> (..., H, W, 3) uint8."""
    x = ((video.float().clamp(-1, 1) + 1) * 127.5).round().to(torch.uint8)
    return x.movedim(-3, -1).cpu().numpy()


class VideoBackboneModule(L.LightningModule):
    """Trajectory-conditioned image-to-video diffusion; subclasses implement the backbone hooks below."""

    backbone_name: ClassVar[str]
    component_classes: ClassVar[dict[str, str]]
    denoiser_name: ClassVar[str]
    temporal_patterns: ClassVar[tuple[str, ...]] = ()

    def __init__(self, cfg: Any, components: dict[str, Any] | None = None) -> None:
        super().__init__()
        self.cfg = to_plain(cfg)
        self.config: BackboneConfig = backbone_config(self.cfg)  # validated once; the code reads only this
        if self.config.name != self.backbone_name:
            raise InputError(f"backbone.name={self.config.name} given to the {self.backbone_name} module")
        self.save_hyperparameters({"cfg": self.cfg})
        comps = components if components is not None else self._load_components()
        self.setup_components(comps)
        self.noise_scheduler = self.make_scheduler()
        self._configure_trainable()
        decay = self.config.train.ema_decay
        self.ema = EMA(self._trainable_named(), float(decay)) if decay else None
        self._ema_step = 0  # the optimizer step count the EMA last followed (it updates when it grows)
        self._decoder_offloaded = False  # train.offload_vae_decoder moved the VAE decoder to the CPU
        self._micro = (-1, 0)  # (global step, micro-batch index within it) of the last training batch
        self.train_fps: list[float] = []  # the clip frame rates seen in training (the export's sampling fps)
        self.train_sources: set[str] = set()  # the data sources of the training clips (the export's `data` block)
        self.strict_loading = True
        self.latent_cache = LatentDistCache() if self.config.train.cache_latents else None

    # ---- hooks every backbone implements -------------------------------------------------------------
    def setup_components(self, components: dict[str, Any]) -> None:
        """Keep the loaded components as attributes."""
        raise NotImplementedError

    def make_scheduler(self) -> Any:
        """The diffusers noise scheduler used for training and sampling."""
        raise NotImplementedError

    @property
    def spatial_factor(self) -> int:
        """Pixels per latent cell of the VAE."""
        raise NotImplementedError

    def check_num_frames(self, num_frames: int) -> None:
        """Raise InputError when the backbone cannot produce `num_frames` frames."""

    def vae_distribution(self, items: torch.Tensor,
                         encode: Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]
                         ) -> tuple[torch.Tensor, torch.Tensor]:
        """The frozen VAE's (mean, std) of `items` through `encode`, from the in-memory latent cache when
        `train.cache_latents` is on (the VAE is frozen in every training mode)."""
        if self.latent_cache is None:
            return encode(items)
        return self.latent_cache.lookup(items, encode)

    def encode_video(self, frames: torch.Tensor, generator: torch.Generator | None,
                     sample: bool = True) -> torch.Tensor:
        """Training target latents (B, T', C, h, w) of frames (B, T, 3, H, W) in [-1, 1]."""
        raise NotImplementedError

    def encode_first_frame(self, image: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        """The conditioning latent (B, C, h, w) of the first frame (B, 3, H, W), as the backbone's pipeline."""
        raise NotImplementedError

    @property
    def bias_unit(self) -> float:
        """One unit of the VAE's scaled (unit-variance) latent in the units of the condition latent."""
        return 1.0

    def training_first_frame(self, image: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        """The conditioning latent in training (a backbone may augment it); by default `encode_first_frame`."""
        return self.encode_first_frame(image, generator)

    def edited_condition(self, first_latent: torch.Tensor, trajectory: TrajectoryCondition,
                         vectors: LatentVectors) -> torch.Tensor:
        """The edited latent on the backbone's latent frames (SVD: one latent per frame, the edited video)."""
        return build_edited_latent(first_latent, trajectory, self.spatial_factor, vectors)

    def first_frame_condition(self, first_latent: torch.Tensor, num_frames: int) -> torch.Tensor:
        """The condition without a trajectory, as the backbone's own pipeline (SVD: the repeated first latent)."""
        return first_latent.expand(num_frames, *first_latent.shape).clone()

    def encode_context(self, image: torch.Tensor, prompts: list[str], fps: torch.Tensor) -> dict[str, torch.Tensor]:
        """Non-latent conditioning (image/text embeddings, micro-conditioning) for a batch."""
        raise NotImplementedError

    def drop_condition(self, cond: torch.Tensor, context: dict, drop: torch.Tensor) -> tuple[torch.Tensor, dict]:
        """Replace the condition of the samples where `drop` is True by the unconditional one (for CFG)."""
        raise NotImplementedError

    def diffusion_loss(self, latents: torch.Tensor, cond: torch.Tensor, context: dict,
                       generator: torch.Generator, weights: torch.Tensor | None = None) -> torch.Tensor:
        """The denoising loss of one batch (fp32 latents and condition; the noisy input and the target are
        built in fp32, then cast to the denoiser's dtype); `weights` (B, T', 1, h, w), mean 1 per sample,
        weight its cells."""
        raise NotImplementedError

    def sample_latents(self, cond: torch.Tensor, context: dict, num_frames: int, num_inference_steps: int,
                       guidance_scale: float, generator: torch.Generator,
                       progress: ProgressFn | None = None) -> torch.Tensor:
        """Denoise from pure noise to clean latents with classifier-free guidance; `progress(done, total)`
        after each step (None: a tqdm bar on stderr)."""
        raise NotImplementedError

    def decode_latents(self, latents: torch.Tensor, num_frames: int) -> torch.Tensor:
        """Frames (B, T, 3, H, W) in [-1, 1] from latents."""
        raise NotImplementedError

    # ---- components, trainable parameters ----------------------------------------------------------
    def component_spec(self) -> dict[str, str]:
        """Component name -> "module:Class" for this configuration."""
        return dict(self.component_classes)

    def _load_components(self) -> dict[str, Any]:
        tiny, pretrained = self.config.tiny, self.config.pretrained
        if pretrained == "???":  # the backbone YAML's mandatory value, left unset
            pretrained = None
        spec = self.component_spec()
        if pretrained:
            return load_components(spec, pretrained)
        if tiny:
            # The same path as real weights: build, save_pretrained, load from the folder.
            with tempfile.TemporaryDirectory(prefix="md3d-tiny-") as tmp:
                save_components(build_tiny(spec, tiny, seed=int(tiny.get("seed", 0))), tmp)
                return load_components(spec, tmp)
        raise CheckpointError(
            f"backbone.pretrained is not set: give a local folder with {', '.join(spec)} "
            f"subfolders (the diffusers layout), e.g. backbone.pretrained=/models/{self.backbone_name}"
        )

    @property
    def denoiser(self) -> torch.nn.Module:
        """The network that is trained (UNet or transformer)."""
        return getattr(self, self.denoiser_name)

    def frozen_modules(self) -> list[torch.nn.Module]:
        """Every component module except the denoiser."""
        return [m for n, m in self.named_children() if n != self.denoiser_name and isinstance(m, torch.nn.Module)]

    def _trainable_named(self) -> dict[str, torch.nn.Parameter]:
        """Trainable parameters by their plain names (as in the checkpoint's state_dict, wrappers removed)."""
        return {clean_name(n): p for n, p in self.named_parameters() if p.requires_grad}

    def _configure_trainable(self) -> None:
        self.requires_grad_(False)
        tc = self.config.train
        mode = tc.mode
        den = self.denoiser
        if mode == "full":
            den.requires_grad_(True)
        elif mode == "temporal":
            if not self.temporal_patterns:
                raise InputError(f"backbone.train.mode=temporal is not available for {self.backbone_name}")
            for n, p in den.named_parameters():
                p.requires_grad_(any(k in n for k in self.temporal_patterns))
        elif mode == "lora":
            from peft import LoraConfig, inject_adapter_in_model

            inject_adapter_in_model(LoraConfig(
                r=int(tc.lora_rank), lora_alpha=int(tc.lora_alpha or tc.lora_rank), init_lora_weights=True,
                target_modules=list(tc.lora_targets),
            ), den)
            from md3d.models.lora import mark_lora_layers

            mark_lora_layers(den)  # their own FSDP units (fp32) apart from the frozen base
        if not any(p.requires_grad for p in den.parameters()):
            raise InputError(f"backbone.train.mode={mode}: no parameter of the {self.denoiser_name} is trainable")
        if tc.gradient_checkpointing:
            den.enable_gradient_checkpointing()
        # frozen_dtype (e.g. bfloat16) halves the memory of VAE / T5 / CLIP and, in LoRA mode, of the frozen
        # denoiser base (the LoRA weights stay fp32; peft casts their input).
        frozen = getattr(torch, self.config.frozen_dtype) if self.config.frozen_dtype else None
        for m in self.frozen_modules():
            m.eval()
            if frozen is not None:
                m.to(frozen)
        if frozen is not None and mode == "lora":
            with torch.no_grad():
                for p in den.parameters():
                    if not p.requires_grad:
                        p.data = p.data.to(frozen)

    def train(self, mode: bool = True) -> VideoBackboneModule:
        """Switch the denoiser's mode; frozen encoders stay in eval mode (no dropout in T5/CLIP)."""
        super().train(mode)
        for m in self.frozen_modules():
            m.eval()
        return self

    # ---- the condition -------------------------------------------------------------------------------
    def condition_latent(self, first_latent: torch.Tensor, trajectory: TrajectoryCondition) -> torch.Tensor:
        """The aligned edited latent for one sample, from its first-frame latent (C, h, w) and trajectory
        (at the frames' resolution).

        `condition: first_frame` in the backbone config gives the usual image-to-video condition instead
        (no trajectory; the evaluation's ablation)."""
        if self.config.condition == "first_frame":
            return self.first_frame_condition(first_latent, trajectory.num_frames)
        vectors = latent_vectors(first_latent, trajectory, self.spatial_factor, self.config.gripper_latent,
                                 self.bias_unit, self.config.object_latent)
        return self.edited_condition(first_latent, trajectory, vectors)

    def condition_from_batch(self, first_latents: torch.Tensor, batch: dict) -> torch.Tensor:
        """Stack `condition_latent` over a batch in the DataModule's format."""
        out = []
        for i in range(first_latents.shape[0]):
            try:
                out.append(self.condition_latent(first_latents[i], TrajectoryCondition.from_batch(batch, i)))
            except InputError as exc:
                key = batch.get("key", ["?"] * (i + 1))[i]
                raise DataError(f"episode {key}: {exc}") from exc
        return torch.stack(out)

    # ---- training ------------------------------------------------------------------------------------
    def _generator(self, *salt: int) -> torch.Generator:
        """A CPU generator fixed by the config seed and `salt`, so resuming replays the same noise."""
        seed = int(self.config.seed)
        for s in salt:
            seed = (seed * 1_000_003 + int(s)) % (2**63)
        return torch.Generator().manual_seed(seed)

    def training_generator(self) -> torch.Generator:
        """The generator of the current training micro-batch: fixed by (seed, global rank, optimizer step,
        micro-batch index within the step), so ranks and accumulated micro-batches draw different noise,
        timesteps, VAE samples and dropout, and a resumed run draws what the first run did."""
        step = int(self.global_step)
        micro = self._micro[1] + 1 if self._micro[0] == step else 0
        self._micro = (step, micro)
        return self._generator(0, int(self.global_rank), step, micro)

    def compute_loss(self, batch: dict, generator: torch.Generator) -> torch.Tensor:
        """Encode, build the condition, apply condition dropout and return the diffusion loss of a batch."""
        frames = batch["frames"]
        b = frames.shape[0]
        with torch.no_grad():
            latents = batch.get("latents")
            if latents is None:
                latents = self.encode_video(frames, generator)
            else:
                self._check_cached(latents, frames, batch.get("key"))
                latents = self.cached_latents(latents.to(frames.device, torch.float32))
            first = self.training_first_frame(frames[:, 0], generator)
            cond = self.condition_from_batch(first, batch)
            context = self.encode_context(frames[:, 0], list(batch["instruction"]),
                                          torch.as_tensor(batch["fps"], dtype=torch.float32))
            p = self.config.train.cond_dropout
            if p > 0:
                drop = (torch.rand(b, generator=generator) < p).to(frames.device)
                cond, context = self.drop_condition(cond, context, drop)
            weights = self.region_weights(batch, latents.shape)
        # fp32 latents and condition: the noise is added and the target built in fp32 (in bfloat16, the
        # small noise levels round away); the backbone casts the denoiser's input to its dtype
        return self.diffusion_loss(latents.float(), cond.float(), context, generator, weights)

    def align_frame_masks(self, masks: torch.Tensor) -> torch.Tensor:
        """Per-frame cell masks (T, h, w) in the latent's time layout (T', h, w); SVD's is per frame."""
        return masks

    def region_weights(self, batch: dict, shape: torch.Size) -> torch.Tensor | None:
        """Loss weights (B, T', 1, h, w) that are `train.region_weight` on the cells the object or the
        gripper covers in each frame (their projected spheres, as the condition paints them) and 1
        elsewhere, normalised to mean 1 per sample; None with region_weight 1 (the plain loss)."""
        rw = float(self.config.train.region_weight)
        if rw == 1.0:
            return None
        w = 1.0 + (rw - 1.0) * self.region_weights_for(batch, shape)
        return w / w.mean(dim=(1, 2, 3, 4), keepdim=True)

    def region_weights_for(self, batch: dict, shape: torch.Size) -> torch.Tensor:
        """(B, T', 1, h, w) float: 1 on the cells the object or gripper covers in a latent frame, else 0."""
        out = []
        for i in range(shape[0]):
            obj, grip = trajectory_masks(shape[-2], shape[-1], TrajectoryCondition.from_batch(batch, i),
                                         self.spatial_factor)
            out.append(self.align_frame_masks((obj | grip).float()).to(torch.float32)[-shape[1]:])
        return torch.stack(out)[:, :, None]

    def latent_frames(self, num_frames: int) -> int:
        """Latent frames the VAE makes from `num_frames` frames (before any 1.5 padding)."""
        return num_frames

    def cached_latents(self, latents: torch.Tensor) -> torch.Tensor:
        """Cached VAE latents from the shards, in the layout `encode_video` returns."""
        return latents

    def _check_cached(self, latents: torch.Tensor, frames: torch.Tensor, key: Any) -> None:
        b, t, _, h, w = frames.shape
        f = self.spatial_factor
        want = (b, self.latent_frames(t), self.vae.config.latent_channels, h // f, w // f)
        if tuple(latents.shape) != want:
            raise DataError(f"cached latents of {key}: expected shape {want} for these clips, got "
                            f"{tuple(latents.shape)} (re-cache them for this backbone and resolution)")

    @property
    def dtype_of_denoiser(self) -> torch.dtype:
        """The denoiser's parameter dtype."""
        return next(self.denoiser.parameters()).dtype

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        """One micro-batch's loss (randomness fixed by seed, rank, optimizer step and micro-batch index)."""
        loss = self.compute_loss(batch, self.training_generator())
        self.log("train/loss", loss, prog_bar=True, batch_size=batch["frames"].shape[0])
        fps = batch.get("fps")
        if fps is not None and len(self.train_fps) < 1024:
            self.train_fps.extend(float(v) for v in torch.as_tensor(fps).reshape(-1).tolist())
        self.train_sources.update(key_source(k) for k in batch.get("key") or [])
        return loss

    def on_fit_start(self) -> None:
        """With `train.offload_vae_decoder`, move the VAE decoder to the CPU (`vae_decoder_on_device` brings it
        back while validation videos decode). With `train.cache_text`, embed the data's instructions once
        (`cache_instructions`) before the first step, so the text encoder can leave the GPU (not when the
        shards cannot all be listed: then it stays and the cache fills as texts come)."""
        if self.config.train.offload_vae_decoder and not self.sharded:  # a sharded VAE is in flat parameters
            for part in self.vae_decoder_parts():
                part.to("cpu")
            self._decoder_offloaded = True
        if not self.config.train.cache_text:
            return
        datamodule = getattr(self.trainer, "datamodule", None)
        listing = getattr(datamodule, "instructions", None)
        texts = listing() if listing is not None else None
        if texts is not None:
            self.cache_instructions(list(texts))

    def on_fit_end(self) -> None:
        """The offloaded VAE decoder returns to the model's device, where sampling after training expects it."""
        if self._decoder_offloaded:
            for part in self.vae_decoder_parts():
                part.to(self.device)
            self._decoder_offloaded = False

    def vae_decoder_parts(self) -> list[torch.nn.Module]:
        """The VAE modules only decoding uses (its decoder and, where the VAE has one, post_quant_conv)."""
        vae = getattr(self, "vae", None)
        parts = (getattr(vae, "decoder", None), getattr(vae, "post_quant_conv", None))
        return [p for p in parts if isinstance(p, torch.nn.Module)]

    @contextlib.contextmanager
    def vae_decoder_on_device(self) -> Iterator[None]:
        """The offloaded VAE decoder on the model's device for the duration, then back on the CPU."""
        parts = self.vae_decoder_parts() if self._decoder_offloaded else []
        for part in parts:
            part.to(self.device)
        try:
            yield
        finally:
            for part in parts:
                part.to("cpu")

    def cache_instructions(self, prompts: list[str]) -> None:
        """Keep the text embeddings of `prompts` (backbones with a text encoder to cache override this)."""

    def on_train_batch_end(self, outputs: Any, batch: Any, batch_idx: int) -> None:
        """Update the EMA once per optimizer step (not per accumulated micro-batch)."""
        self._follow_optimizer_step()

    def _follow_optimizer_step(self) -> None:
        """The EMA update of an optimizer step not yet followed (once per step, whoever calls first)."""
        if self.ema is not None and int(self.global_step) > self._ema_step:
            self.ema.update()
            self._ema_step = int(self.global_step)

    @property
    def _strategy(self) -> Any:
        return getattr(self._trainer, "strategy", None) if self._trainer is not None else None

    @property
    def sharded(self) -> bool:
        """Whether the trainer shards the parameters (FSDP, DeepSpeed ZeRO-3): forwards are collective."""
        strategy = self._strategy
        name = type(strategy).__name__
        return "FSDP" in name or ("DeepSpeed" in name and bool(getattr(strategy, "zero_stage_3", False)))

    def validation_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        """Validation loss with fixed noise; the first batch also renders side-by-side videos (on every rank
        when the model is sharded, since its forwards are collective; rank 0 writes them)."""
        with self.ema_weights():
            loss = self.compute_loss(batch, self._generator(1, int(self.global_rank), 10**9, batch_idx))
            self.log("val/loss", loss, prog_bar=True, batch_size=batch["frames"].shape[0], sync_dist=True)
            n = self.config.val.num_videos
            if batch_idx == 0 and n > 0 and (self.global_rank == 0 or self.sharded):
                self._log_videos(batch, n, write=self.global_rank == 0)
        return loss

    def _log_videos(self, batch: dict, n: int, write: bool = True) -> None:
        from md3d.viz.video import side_by_side_video

        root = Path(self.trainer.default_root_dir if self.trainer else ".") / "val_videos"
        paths = []
        for i in range(min(n, batch["frames"].shape[0])):
            image = to_uint8(batch["frames"][i, 0])
            with self.vae_decoder_on_device():
                res = self.generate(image, TrajectoryCondition.from_batch(batch, i), prompt=batch["instruction"][i],
                                    seed=i, num_inference_steps=self.config.val.num_inference_steps,
                                    progress=lambda done, total: None)
            if not write:
                continue
            path = root / f"step{self.global_step:07d}_{i}.mp4"
            side_by_side_video(to_uint8(batch["frames"][i]), res.frames, batch["K"][i].cpu().numpy(),
                               batch["gripper"][i].cpu().numpy(), batch["object"][i].cpu().numpy(), path,
                               fps=float(batch["fps"][i]), closed=batch["closed"][i].cpu().numpy())
            paths.append(path)
        for logger in self.loggers if write else []:
            if type(logger).__name__ == "WandbLogger":
                import wandb

                logger.experiment.log({"val/videos": [wandb.Video(str(p), format="mp4") for p in paths],
                                       "trainer/global_step": self.global_step})

    def configure_optimizers(self) -> dict:
        """AdamW over the trainable parameters with a linear warm-up, stepped every optimiser step."""
        tc = self.config.train
        params = [p for p in self.parameters() if p.requires_grad]
        opt = torch.optim.AdamW(params, lr=tc.lr, betas=tuple(tc.betas), weight_decay=tc.weight_decay, eps=tc.eps)
        warmup = max(1, int(tc.warmup_steps))
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: min(1.0, (s + 1) / warmup))
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}

    def configure_gradient_clipping(self, optimizer: torch.optim.Optimizer, gradient_clip_val: float | None = None,
                                    gradient_clip_algorithm: str | None = None) -> None:
        """Clip as the trainer is configured; under FSDP the norm is the whole model's, over every rank's
        shards (the root FSDP module's `clip_grad_norm_`, which Lightning's FSDP precision refuses to do)."""
        from md3d.models.clipping import fsdp_clip_grad_norm

        if not fsdp_clip_grad_norm(self._strategy, gradient_clip_val, gradient_clip_algorithm):
            super().configure_gradient_clipping(optimizer, gradient_clip_val, gradient_clip_algorithm)

    # ---- checkpoints: only what trains (frozen weights come from the pretrained folder) -------------
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        """Keep only trainable weights (+ EMA, the EMA's step, the training fps) in Lightning checkpoints.

        Names are compared without FSDP's wrapper prefixes (its state_dict uses plain names). DeepSpeed
        keeps the weights in its own files (frozen ones excluded by `exclude_frozen_parameters`), so its
        client state has no state_dict."""
        keep = set(self._trainable_named())
        if "state_dict" in checkpoint:
            checkpoint["state_dict"] = {k: v for k, v in checkpoint["state_dict"].items() if clean_name(k) in keep}
        if self.ema is not None:
            # ModelCheckpoint saves in its on_train_batch_end, which runs before this module's: the step's EMA
            # update goes in first, so a resumed run's EMA is the uninterrupted one's.
            self._follow_optimizer_step()
            checkpoint["md3d_ema"] = self.ema.state_dict()
            checkpoint["md3d_ema_step"] = self._ema_step
        checkpoint["md3d_train_fps"] = list(self.train_fps)
        checkpoint["md3d_train_sources"] = sorted(self.train_sources)

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        """Fill the frozen weights from the loaded components so strict loading still checks names."""
        sd = checkpoint.get("state_dict")
        if sd is not None:  # absent in DeepSpeed's client state: the engine loads the weights itself
            own = self.state_dict()
            unknown = set(sd) - set(own)
            if unknown:
                raise CheckpointError(f"checkpoint has {len(unknown)} unknown weights, e.g. {sorted(unknown)[0]}")
            for k, v in own.items():
                sd.setdefault(k, v)
        if self.ema is not None and "md3d_ema" in checkpoint:
            self.ema.load_state_dict(checkpoint["md3d_ema"])
            self._ema_step = int(checkpoint.get("md3d_ema_step", checkpoint.get("global_step", 0)))
        self.train_fps = [float(v) for v in checkpoint.get("md3d_train_fps", [])]
        self.train_sources = {str(v) for v in checkpoint.get("md3d_train_sources", [])}

    def setup(self, stage: str) -> None:
        """Refuse EMA under sharded training (its shadows would follow unsharded parameter objects); FSDP
        and DeepSpeed load a checkpoint's (trainable-only) weights themselves, before `on_load_checkpoint`
        could fill in the frozen ones, so they load non-strictly."""
        if self.sharded or "DeepSpeed" in type(self._strategy).__name__:
            self.strict_loading = False  # their checkpoints hold the trainable weights only
        if stage == "fit" and self.ema is not None and self.sharded:
            raise InputError("backbone.train.ema_decay is not supported with FSDP / ZeRO-3 sharding; "
                             "set backbone.train.ema_decay=null or use trainer=ddp / deepspeed (stage 2)")

    @contextlib.contextmanager
    def ema_weights(self) -> Iterator[None]:
        """Use the EMA weights inside the block when EMA is on."""
        if self.ema is None:
            yield
        else:
            with self.ema.swapped_in():
                yield

    # ---- export --------------------------------------------------------------------------------------
    def export_components(self) -> dict[str, Any]:
        """The components as `export` saves them: a LoRA denoiser merged into an fp32 copy (on the CPU)."""
        from md3d.models.lora_merge import merged_lora_copy

        comps = {n: getattr(self, n) for n in self.component_spec()}
        comps[self.denoiser_name] = merged_lora_copy(self.denoiser)
        return comps

    pipeline_class: ClassVar[str] = ""  # the diffusers pipeline that loads an export
    pipeline_components: ClassVar[tuple[str, ...]] = ()

    def sampling_fps(self) -> float:
        """The fps of the micro-conditioning: `sampling.fps`, else the median fps of the training clips."""
        if self.config.sampling.fps is not None:
            return float(self.config.sampling.fps)
        if self.train_fps:
            return float(np.median(self.train_fps))
        raise InputError("backbone.sampling.fps is null (the fps of the training clips), but this model has not "
                         "been trained here; set backbone.sampling.fps=<frames per second>")

    def model_index(self, comps: dict[str, Any] | None = None) -> dict[str, Any]:
        """diffusers' model_index.json for the export (of `comps`, by default `export_components()`), so
        `<Pipeline>.from_pretrained(export)` loads it."""
        import diffusers

        comps = self.export_components() if comps is None else comps
        index: dict[str, Any] = {"_class_name": self.pipeline_class, "_diffusers_version": diffusers.__version__}
        for name in self.pipeline_components:
            obj = self.noise_scheduler if name == "scheduler" else comps[name]
            index[name] = [type(obj).__module__.split(".")[0], type(obj).__name__]
        return index

    def export(self, directory: str | Path, global_step: int | None = None) -> Path:
        """Write a diffusers-layout folder (save_pretrained per component, scheduler, model_index.json,
        md3d.json with a `sampling` block), atomically."""
        from md3d.utils.atomic import atomic_dir

        cfg = copy.deepcopy(self.cfg)
        cfg["tiny"], cfg["pretrained"] = None, None
        if cfg["train"]["mode"] == "lora":
            cfg["train"]["mode"] = "full"  # the LoRA weights are merged into the exported denoiser
        fps = self.sampling_fps()
        if self.train_fps and abs(float(np.median(self.train_fps)) - fps) > 1e-6:
            log.warning("export: backbone.sampling.fps=%s differs from the training clips' fps %s",
                        fps, float(np.median(self.train_fps)))
        cfg["sampling"]["fps"] = fps
        if global_step is None:
            global_step = int(self.global_step) if self._trainer is not None else 0
        with self.ema_weights(), atomic_dir(directory) as tmp:
            comps = self.export_components()  # once: a LoRA denoiser is a merged copy
            save_components(comps, tmp)
            self.noise_scheduler.save_pretrained(tmp / "scheduler")
            (tmp / "model_index.json").write_text(json.dumps(self.model_index(comps), indent=2))
            meta = {"format": EXPORT_FORMAT, "version": EXPORT_VERSION, "backbone": self.backbone_name,
                    "global_step": int(global_step), "config": cfg,
                    "sampling": {"backbone": self.backbone_name, "num_frames": self.config.num_frames,
                                 "height": self.config.height, "width": self.config.width, "fps": fps},
                    # what it learnt from: sampling warns when a real image meets a synthetic-only model
                    "data": {"sources": sorted(self.train_sources),
                             "image_size": [self.config.height, self.config.width],
                             "num_frames": self.config.num_frames}}
            (tmp / EXPORT_META).write_text(json.dumps(meta, indent=2))
        return Path(directory)

    # ---- generation ----------------------------------------------------------------------------------
    def _prepare_image(self, image: np.ndarray) -> torch.Tensor:
        """uint8 (H, W, 3) -> (3, height, width) in [-1, 1] at the backbone's resolution."""
        img = np.asarray(image)
        if img.ndim != 3 or img.shape[-1] != 3 or img.dtype != np.uint8:
            raise InputError(f"image: expected uint8 (H, W, 3), got {img.dtype} {img.shape}")
        h, w = self.config.height, self.config.width
        x = torch.as_tensor(img, device=self.device).permute(2, 0, 1).float() / 127.5 - 1.0
        if img.shape[:2] != (h, w):
            x = F.interpolate(x[None], size=(h, w), mode="bilinear", antialias=True, align_corners=False)[0]
        return x

    def prepare_inputs(self, image: np.ndarray, trajectory: TrajectoryCondition) -> tuple[torch.Tensor,
                                                                                         TrajectoryCondition]:
        """The image and the trajectory at the backbone's resolution (the trajectory's mask must match the image)."""
        if tuple(np.asarray(image).shape[:2]) != trajectory.size:
            raise InputError(f"trajectory: its object mask is {trajectory.size}, the image {np.asarray(image).shape[:2]}")
        x = self._prepare_image(image)
        return x, trajectory.to_resolution(self.config.height, self.config.width)

    @torch.no_grad()
    def generate(self, image: np.ndarray, trajectory: TrajectoryCondition, prompt: str = "", seed: int = 0,
                 num_inference_steps: int | None = None, guidance_scale: float | None = None,
                 progress: ProgressFn | None = None) -> GenerationResult:
        """Generate a video following `trajectory` (K and mask at the image's resolution) from `image`
        (uint8 (H, W, 3)); frames at the backbone's (height, width), uint8.

        `progress(steps_done, total_steps)` is called after each denoising step (None: a tqdm bar on
        stderr). Timings: encode, edit (building the condition), denoise, decode, total."""
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        if not isinstance(trajectory, TrajectoryCondition):
            raise InputError(f"trajectory: expected a TrajectoryCondition, got {type(trajectory).__name__}")
        num_frames = trajectory.num_frames
        self.check_num_frames(num_frames)
        s_cfg = self.config.sampling
        steps = int(num_inference_steps or s_cfg.num_inference_steps)
        gs = float(guidance_scale if guidance_scale is not None else s_cfg.guidance_scale)
        gen = torch.Generator().manual_seed(int(seed))
        was_training = self.training
        self.eval()
        try:
            x, traj = self.prepare_inputs(image, trajectory)
            fps = torch.tensor([float(traj.fps if traj.fps is not None else self.sampling_fps())])
            first = self.encode_first_frame(x[None], gen)
            t_edit = time.perf_counter()
            cond = self.condition_latent(first[0], traj)[None]
            timings["edit"] = time.perf_counter() - t_edit
            context = self.encode_context(x[None], [prompt], fps)
            timings["encode"] = time.perf_counter() - t0 - timings["edit"]
            t1 = time.perf_counter()
            latents = self.sample_latents(cond.to(self.dtype_of_denoiser), context, num_frames, steps, gs, gen,
                                          progress)
            timings["denoise"] = time.perf_counter() - t1
            t2 = time.perf_counter()
            video = self.decode_latents(latents, num_frames)[0]
            timings["decode"] = time.perf_counter() - t2
        finally:
            self.train(was_training)
        masks = condition_masks(first.shape[-2], first.shape[-1], traj, self.spatial_factor)
        timings["total"] = time.perf_counter() - t0
        return GenerationResult(frames=to_uint8(video), condition_masks=masks, timings=timings)
