"""The shared LightningModule of every backbone: training loop, validation, optimisers, EMA, export, generation.

A backbone subclass supplies the model-specific steps (components, VAE encode/decode, the context,
temporal alignment of the edited latent, the diffusion loss and the sampling loop); everything else,
including building the condition through `md3d.latent_edit`, lives here once.
"""

from __future__ import annotations

import contextlib
import copy
import json
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import lightning as L
import numpy as np
import torch
import torch.nn.functional as F

from md3d.errors import CheckpointError, DataError, InputError
from md3d.geometry import as_intrinsics, scale_intrinsics
from md3d.latent_edit import (
    GripperLatentConfig,
    build_edited_latent,
    condition_masks,
    gripper_vectors,
    pool_object_vector,
)
from md3d.models.components import build_tiny, load_components, save_components
from md3d.models.ema import EMA

EXPORT_FORMAT = "md3d-export"
EXPORT_VERSION = 1
EXPORT_META = "md3d.json"


@dataclass
class GenerationResult:
    """A generated video: frames uint8 (T, H, W, 3), painted regions (T, h, w) uint8, timings in seconds."""

    frames: np.ndarray
    condition_masks: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)


def to_plain(cfg: Any) -> dict:
    """A resolved plain dict from a DictConfig / dict."""
    try:
        from omegaconf import DictConfig, OmegaConf

        if isinstance(cfg, DictConfig):
            return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
    except ImportError:  # pragma: no cover
        pass
    return copy.deepcopy(dict(cfg))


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
        self.save_hyperparameters({"cfg": self.cfg})
        self.train_cfg: dict = dict(self.cfg.get("train") or {})
        comps = components if components is not None else self._load_components()
        self.setup_components(comps)
        self.noise_scheduler = self.make_scheduler()
        self.gripper_cfg = GripperLatentConfig(**(self.cfg.get("gripper_latent") or {}))
        self._configure_trainable()
        decay = self.train_cfg.get("ema_decay")
        self.ema = EMA(self._trainable_named(), float(decay)) if decay else None
        self.strict_loading = True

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

    def encode_video(self, frames: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        """Training target latents (B, T', C, h, w) of frames (B, T, 3, H, W) in [-1, 1]."""
        raise NotImplementedError

    def encode_first_frame(self, image: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        """The conditioning latent (B, C, h, w) of the first frame (B, 3, H, W), as the backbone's pipeline."""
        raise NotImplementedError

    def edited_condition(self, first_latent: torch.Tensor, *edit_args: Any) -> torch.Tensor:
        """The edited latent on the backbone's latent frames; `edit_args` as `build_edited_latent` after
        the first latent (SVD: one latent per frame, so the edited video itself)."""
        return build_edited_latent(first_latent, *edit_args)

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
                       generator: torch.Generator) -> torch.Tensor:
        """The denoising loss of one batch."""
        raise NotImplementedError

    def sample_latents(self, cond: torch.Tensor, context: dict, num_frames: int, num_inference_steps: int,
                       guidance_scale: float, generator: torch.Generator) -> torch.Tensor:
        """Denoise from pure noise to clean latents with classifier-free guidance."""
        raise NotImplementedError

    def decode_latents(self, latents: torch.Tensor, num_frames: int) -> torch.Tensor:
        """Frames (B, T, 3, H, W) in [-1, 1] from latents."""
        raise NotImplementedError

    # ---- components, trainable parameters ----------------------------------------------------------
    def component_spec(self) -> dict[str, str]:
        """Component name -> "module:Class" for this configuration."""
        return dict(self.component_classes)

    def _load_components(self) -> dict[str, Any]:
        tiny, pretrained = self.cfg.get("tiny"), self.cfg.get("pretrained")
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
        return {n: p for n, p in self.named_parameters() if p.requires_grad}

    def _configure_trainable(self) -> None:
        self.requires_grad_(False)
        mode = self.train_cfg.get("mode", "full")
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
                r=int(self.train_cfg.get("lora_rank", 16)),
                lora_alpha=int(self.train_cfg.get("lora_alpha") or self.train_cfg.get("lora_rank", 16)),
                init_lora_weights=True,
                target_modules=list(self.train_cfg.get("lora_targets", ["to_q", "to_k", "to_v", "to_out.0"])),
            ), den)
        else:
            raise InputError(f"backbone.train.mode must be full, temporal or lora, got {mode!r}")
        if not any(p.requires_grad for p in den.parameters()):
            raise InputError(f"backbone.train.mode={mode}: no parameter of the {self.denoiser_name} is trainable")
        if self.train_cfg.get("gradient_checkpointing"):
            den.enable_gradient_checkpointing()
        frozen_dtype = self.cfg.get("frozen_dtype")  # e.g. bfloat16: halve the memory of VAE / T5 / CLIP
        if frozen_dtype and not hasattr(torch, str(frozen_dtype)):
            raise InputError(f"backbone.frozen_dtype must be a torch dtype name (bfloat16, float16), got {frozen_dtype}")
        for m in self.frozen_modules():
            m.eval()
            if frozen_dtype:
                m.to(getattr(torch, str(frozen_dtype)))

    def train(self, mode: bool = True) -> VideoBackboneModule:
        """Switch the denoiser's mode; frozen encoders stay in eval mode (no dropout in T5/CLIP)."""
        super().train(mode)
        for m in self.frozen_modules():
            m.eval()
        return self

    # ---- the condition -------------------------------------------------------------------------------
    def condition_from_tracks(self, first_latent: torch.Tensor, K: Any, gripper_xyz: Any, object_xyz: Any,
                              closed: Any, object_mask: Any, object_radius: float,
                              gripper_radius: float) -> torch.Tensor:
        """The aligned edited latent for one sample, from its first-frame latent (C, h, w) and tracks.

        `condition: first_frame` in the backbone config gives the usual image-to-video condition instead
        (no trajectory; the evaluation's ablation)."""
        mode = self.cfg.get("condition", "edited")
        if mode == "first_frame":
            return self.first_frame_condition(first_latent, len(gripper_xyz))
        if mode != "edited":
            raise InputError(f"backbone.condition must be edited or first_frame, got {mode!r}")
        f = self.spatial_factor
        obj_v = pool_object_vector(first_latent, object_mask)
        grip_v, open_b, closed_b = gripper_vectors(first_latent, K, f, torch.as_tensor(gripper_xyz)[0],
                                                   gripper_radius, self.gripper_cfg)
        return self.edited_condition(first_latent, K, f, gripper_xyz, object_xyz, closed, object_radius,
                                     gripper_radius, obj_v, grip_v, open_b, closed_b)

    def condition_from_batch(self, first_latents: torch.Tensor, batch: dict) -> torch.Tensor:
        """Stack `condition_from_tracks` over a batch in the DataModule's format."""
        out = []
        for i in range(first_latents.shape[0]):
            try:
                out.append(self.condition_from_tracks(
                    first_latents[i], batch["K"][i], batch["gripper"][i], batch["object"][i], batch["closed"][i],
                    batch["mask"][i], float(batch["object_radius"][i]), float(batch["gripper_radius"][i])))
            except InputError as exc:
                key = batch.get("key", ["?"] * (i + 1))[i]
                raise DataError(f"episode {key}: {exc}") from exc
        return torch.stack(out)

    # ---- training ------------------------------------------------------------------------------------
    def _generator(self, *salt: int) -> torch.Generator:
        """A CPU generator fixed by the config seed and `salt` (the step), so resuming replays the same noise."""
        seed = int(self.cfg.get("seed", 0))
        for s in salt:
            seed = (seed * 1_000_003 + int(s)) % (2**63)
        return torch.Generator().manual_seed(seed)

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
            first = self.encode_first_frame(frames[:, 0], generator)
            cond = self.condition_from_batch(first, batch)
            context = self.encode_context(frames[:, 0], list(batch["instruction"]),
                                          torch.as_tensor(batch["fps"], dtype=torch.float32))
            p = float(self.train_cfg.get("cond_dropout", 0.0))
            if p > 0:
                drop = (torch.rand(b, generator=generator) < p).to(frames.device)
                cond, context = self.drop_condition(cond, context, drop)
        return self.diffusion_loss(latents.to(self.dtype_of_denoiser), cond.to(self.dtype_of_denoiser),
                                   context, generator)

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
        """One optimisation step's loss (noise fixed by seed and global step)."""
        loss = self.compute_loss(batch, self._generator(self.global_step))
        self.log("train/loss", loss, prog_bar=True, batch_size=batch["frames"].shape[0])
        return loss

    def on_train_batch_end(self, outputs: Any, batch: Any, batch_idx: int) -> None:
        """Update the EMA after each optimiser step."""
        if self.ema is not None:
            self.ema.update()

    def validation_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        """Validation loss with fixed noise; the first batch also renders side-by-side videos."""
        with self.ema_weights():
            loss = self.compute_loss(batch, self._generator(10**9, batch_idx))
            self.log("val/loss", loss, prog_bar=True, batch_size=batch["frames"].shape[0], sync_dist=True)
            n = int((self.cfg.get("val") or {}).get("num_videos", 0))
            if batch_idx == 0 and n > 0 and self.global_rank == 0:
                self._log_videos(batch, n)
        return loss

    def _log_videos(self, batch: dict, n: int) -> None:
        from md3d.viz.video import side_by_side_video

        val_cfg = self.cfg.get("val") or {}
        root = Path(self.trainer.default_root_dir if self.trainer else ".") / "val_videos"
        paths = []
        for i in range(min(n, batch["frames"].shape[0])):
            image = to_uint8(batch["frames"][i, 0])
            res = self.generate(
                image, batch["K"][i].cpu().numpy(), batch["gripper"][i].cpu().numpy(),
                batch["object"][i].cpu().numpy(), batch["closed"][i].cpu().numpy(),
                batch["mask"][i].cpu().numpy() > 0.5, float(batch["object_radius"][i]),
                float(batch["gripper_radius"][i]), prompt=batch["instruction"][i], seed=i,
                num_inference_steps=int(val_cfg.get("num_inference_steps", 4)),
            )
            path = root / f"step{self.global_step:07d}_{i}.mp4"
            side_by_side_video(to_uint8(batch["frames"][i]), res.frames, batch["K"][i].cpu().numpy(),
                               batch["gripper"][i].cpu().numpy(), batch["object"][i].cpu().numpy(), path,
                               fps=float(batch["fps"][i]), closed=batch["closed"][i].cpu().numpy())
            paths.append(path)
        for logger in self.loggers:
            if type(logger).__name__ == "WandbLogger":
                import wandb

                logger.experiment.log({"val/videos": [wandb.Video(str(p), format="mp4") for p in paths],
                                       "trainer/global_step": self.global_step})

    def configure_optimizers(self) -> dict:
        """AdamW over the trainable parameters with a linear warm-up, stepped every optimiser step."""
        tc = self.train_cfg
        params = [p for p in self.parameters() if p.requires_grad]
        opt = torch.optim.AdamW(params, lr=float(tc.get("lr", 1e-5)), betas=tuple(tc.get("betas", (0.9, 0.999))),
                                weight_decay=float(tc.get("weight_decay", 1e-2)), eps=float(tc.get("eps", 1e-8)))
        warmup = max(1, int(tc.get("warmup_steps", 0)))
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: min(1.0, (s + 1) / warmup))
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}

    # ---- checkpoints: only what trains (frozen weights come from the pretrained folder) -------------
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        """Keep only trainable weights (+ EMA) in Lightning checkpoints."""
        keep = set(self._trainable_named())
        checkpoint["state_dict"] = {k: v for k, v in checkpoint["state_dict"].items() if k in keep}
        if self.ema is not None:
            checkpoint["md3d_ema"] = self.ema.state_dict()

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        """Fill the frozen weights from the loaded components so strict loading still checks names."""
        sd = checkpoint["state_dict"]
        unknown = set(sd) - set(self.state_dict())
        if unknown:
            raise CheckpointError(f"checkpoint has {len(unknown)} unknown weights, e.g. {sorted(unknown)[0]}")
        for k, v in self.state_dict().items():
            sd.setdefault(k, v)
        if self.ema is not None and "md3d_ema" in checkpoint:
            self.ema.load_state_dict(checkpoint["md3d_ema"])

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
        """The components as they are saved by `export` (LoRA merged into the denoiser)."""
        comps = {n: getattr(self, n) for n in self.component_spec()}
        from peft.tuners.tuners_utils import BaseTunerLayer

        den = self.denoiser
        if any(isinstance(m, BaseTunerLayer) for m in den.modules()):
            from diffusers.utils import recurse_remove_peft_layers

            den = copy.deepcopy(den)
            for m in den.modules():
                if isinstance(m, BaseTunerLayer):
                    m.merge()
            recurse_remove_peft_layers(den)
        comps[self.denoiser_name] = den
        return comps

    def export(self, directory: str | Path) -> Path:
        """Write a diffusers-layout folder (save_pretrained per component, scheduler, md3d.json), atomically."""
        from md3d.utils.atomic import atomic_dir

        cfg = copy.deepcopy(self.cfg)
        cfg["tiny"], cfg["pretrained"] = None, None
        cfg.setdefault("train", {})["mode"] = "full" if cfg.get("train", {}).get("mode") == "lora" else \
            cfg.get("train", {}).get("mode", "full")
        with self.ema_weights(), atomic_dir(directory) as tmp:
            save_components(self.export_components(), tmp)
            self.noise_scheduler.save_pretrained(tmp / "scheduler")
            meta = {"format": EXPORT_FORMAT, "version": EXPORT_VERSION, "backbone": self.backbone_name,
                    "global_step": int(self.global_step) if self._trainer is not None else 0, "config": cfg}
            (tmp / EXPORT_META).write_text(json.dumps(meta, indent=2))
        return Path(directory)

    # ---- generation ----------------------------------------------------------------------------------
    def _prepare_image(self, image: np.ndarray, K: Any, mask: np.ndarray) -> tuple[torch.Tensor, np.ndarray,
                                                                                     torch.Tensor]:
        img = np.asarray(image)
        if img.ndim != 3 or img.shape[-1] != 3 or img.dtype != np.uint8:
            raise InputError(f"image: expected uint8 (H, W, 3), got {img.dtype} {img.shape}")
        m = np.asarray(mask)
        if m.shape != img.shape[:2]:
            raise InputError(f"object_mask: expected {img.shape[:2]}, got {m.shape}")
        h0, w0 = img.shape[:2]
        h, w = int(self.cfg["height"]), int(self.cfg["width"])
        x = torch.as_tensor(img, device=self.device).permute(2, 0, 1).float() / 127.5 - 1.0
        mt = torch.as_tensor(m.astype(np.float32), device=self.device)
        Km = as_intrinsics(K)
        if (h0, w0) != (h, w):
            x = F.interpolate(x[None], size=(h, w), mode="bilinear", antialias=True, align_corners=False)[0]
            mt = F.interpolate(mt[None, None], size=(h, w), mode="nearest-exact")[0, 0]
            Km = scale_intrinsics(Km, w / w0, h / h0)
        return x, Km, mt

    @torch.no_grad()
    def generate(self, image: np.ndarray, K: Any, gripper_xyz: Any, object_xyz: Any, closed: Any,
                 object_mask: np.ndarray, object_radius: float, gripper_radius: float, prompt: str = "",
                 seed: int = 0, num_inference_steps: int | None = None,
                 guidance_scale: float | None = None) -> GenerationResult:
        """Generate a video following the trajectory; frames at the backbone's (height, width), uint8."""
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        g_xyz = np.asarray(gripper_xyz, np.float32)
        o_xyz = np.asarray(object_xyz, np.float32)
        if g_xyz.ndim != 2 or g_xyz.shape[1] != 3 or o_xyz.shape != g_xyz.shape:
            raise InputError(f"gripper_xyz/object_xyz: expected two (T, 3) arrays, got {g_xyz.shape}, {o_xyz.shape}")
        num_frames = g_xyz.shape[0]
        self.check_num_frames(num_frames)
        s_cfg = self.cfg.get("sampling") or {}
        steps = int(num_inference_steps or s_cfg.get("num_inference_steps", 25))
        gs = float(guidance_scale if guidance_scale is not None else s_cfg.get("guidance_scale", 3.0))
        gen = torch.Generator().manual_seed(int(seed))
        was_training = self.training
        self.eval()
        try:
            x, Km, mask = self._prepare_image(image, K, object_mask)
            fps = torch.tensor([float(s_cfg.get("fps", 5.0))])
            first = self.encode_first_frame(x[None], gen)
            cond = self.condition_from_tracks(first[0], Km, g_xyz, o_xyz, np.asarray(closed).astype(bool),
                                              mask, object_radius, gripper_radius)[None]
            context = self.encode_context(x[None], [prompt], fps)
            timings["encode"] = time.perf_counter() - t0
            t1 = time.perf_counter()
            latents = self.sample_latents(cond.to(self.dtype_of_denoiser), context, num_frames, steps, gs, gen)
            timings["denoise"] = time.perf_counter() - t1
            t2 = time.perf_counter()
            video = self.decode_latents(latents, num_frames)[0]
            timings["decode"] = time.perf_counter() - t2
        finally:
            self.train(was_training)
        masks = condition_masks(first.shape[-2], first.shape[-1], Km, self.spatial_factor, g_xyz, o_xyz,
                                object_radius, gripper_radius)
        timings["total"] = time.perf_counter() - t0
        return GenerationResult(frames=to_uint8(video), condition_masks=masks, timings=timings)
