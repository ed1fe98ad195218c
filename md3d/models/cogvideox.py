"""CogVideoX image-to-video backbone: v-prediction with the edited, temporally pooled latent in place of the image latent."""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F

from md3d.errors import InputError
from md3d.latent_edit import (
    LatentVectors,
    TrajectoryCondition,
    build_pooled_edited_latent,
    cogvideox_temporal_pool,
    pad_latent_frames,
    unpad_latent_frames,
)
from md3d.models.base import ProgressFn, VideoBackboneModule, denoising_progress
from md3d.models.components import COGVIDEOX_COMPONENTS
from md3d.models.latent_cache import TextEmbeddingCache


def _randn(shape: tuple[int, ...], generator: torch.Generator | None, like: torch.Tensor) -> torch.Tensor:
    return torch.randn(shape, generator=generator).to(device=like.device, dtype=like.dtype)


class CogVideoXModule(VideoBackboneModule):
    """CogVideoXTransformer3DModel + AutoencoderKLCogVideoX + T5, as diffusers' CogVideoX I2V pipeline.

    Transformer input: `cat([noisy_latents, condition], dim=2)` (2 x 16 = 32 channels for 5B-I2V) where the
    condition is the edited latent video pooled 1 + 4k -> 1 + k in time (and padded in front for
    CogVideoX 1.5's patch_size_t = 2, as the pipeline pads the noise latent). RoPE and `ofs` (1.5) are
    computed as the pipeline does; the text is the instruction through T5.
    """

    backbone_name = "cogvideox"
    component_classes = COGVIDEOX_COMPONENTS
    denoiser_name = "transformer"
    pipeline_class = "CogVideoXImageToVideoPipeline"
    pipeline_components = ("scheduler", "text_encoder", "tokenizer", "transformer", "vae")

    def setup_components(self, components: dict[str, Any]) -> None:
        """Transformer, VAE, T5 encoder and tokenizer."""
        self.transformer = components["transformer"]
        self.vae = components["vae"]
        self.text_encoder = components["text_encoder"]
        self.tokenizer = components["tokenizer"]
        if self.config.vae_tiling:
            self.vae.enable_tiling()
        self.text_cache = TextEmbeddingCache() if self.config.train.cache_text else None
        if self.transformer.config.in_channels != 2 * self.vae.config.latent_channels:
            raise InputError(f"CogVideoX transformer in_channels={self.transformer.config.in_channels} must be "
                             f"twice the VAE's latent_channels={self.vae.config.latent_channels}")

    def make_scheduler(self) -> Any:
        """CogVideoXDPMScheduler (or CogVideoXDDIMScheduler with sampling.sampler=ddim), v-prediction."""
        from diffusers import CogVideoXDDIMScheduler, CogVideoXDPMScheduler

        kw = {"beta_schedule": "scaled_linear", "beta_start": 0.00085, "beta_end": 0.012,
              "prediction_type": "v_prediction", "rescale_betas_zero_snr": True, "timestep_spacing": "trailing",
              "set_alpha_to_one": True, "clip_sample": False, "snr_shift_scale": 1.0}
        kw.update(self.config.scheduler)
        sampler = self.config.sampling.sampler
        return (CogVideoXDPMScheduler if sampler == "dpm" else CogVideoXDDIMScheduler)(**kw)

    @property
    def spatial_factor(self) -> int:
        """2 ** (number of VAE blocks - 1) (8 for the real VAE)."""
        return 2 ** (len(self.vae.config.block_out_channels) - 1)

    @property
    def temporal_factor(self) -> int:
        """Frames per latent frame after the first (4)."""
        return int(self.vae.config.temporal_compression_ratio)

    @property
    def patch_size_t(self) -> int | None:
        """Temporal patch size (2 for CogVideoX 1.5, None for 1.0)."""
        return self.transformer.config.patch_size_t

    def check_num_frames(self, num_frames: int) -> None:
        """CogVideoX needs 1 + 4k frames."""
        if (num_frames - 1) % self.temporal_factor:
            raise InputError(f"CogVideoX generates 1 + {self.temporal_factor}k frames (e.g. 49), got {num_frames}")

    def latent_frames(self, num_frames: int) -> int:
        """1 + (T - 1) / 4 latent frames."""
        return (num_frames - 1) // self.temporal_factor + 1

    def _latent_scale(self) -> float:
        sf = float(self.vae.config.scaling_factor)
        return 1.0 / sf if self.vae.config.invert_scale_latents else sf

    @property
    def bias_unit(self) -> float:
        """The image latent is VAE latent x `_latent_scale()`; a scaled-latent unit is VAE latent x sf
        (1 for CogVideoX 1.0, whose image latent is the scaled latent)."""
        return self._latent_scale() / float(self.vae.config.scaling_factor)

    def encode_video(self, frames: torch.Tensor, generator: torch.Generator | None,
                     sample: bool = True) -> torch.Tensor:
        """Scaled VAE samples (`sample=False`: modes) (B, T', C, h, w), padded in front for patch_size_t."""
        self.check_num_frames(frames.shape[1])
        mean, std = self.vae_distribution(frames.permute(0, 2, 1, 3, 4), self._clip_distribution)
        lat = mean + std * _randn(tuple(mean.shape), generator, mean) if sample else mean
        return self.cached_latents(lat.permute(0, 2, 1, 3, 4) * float(self.vae.config.scaling_factor))

    def _clip_distribution(self, clips: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        dist = self.vae.encode(clips.to(self.vae.dtype)).latent_dist  # the causal 3D VAE: a clip at a time
        return dist.mean, dist.std

    def align_frame_masks(self, masks: torch.Tensor) -> torch.Tensor:
        """Per-frame masks pooled in time as the condition is (frame 0, then one per 4 frames: a cell counts
        if it is covered in any of its frames), padded in front for patch_size_t."""
        pooled = cogvideox_temporal_pool(masks, dim=0, temporal_factor=self.temporal_factor) > 0
        return pad_latent_frames(pooled.float(), self.patch_size_t, dim=0)

    def cached_latents(self, latents: torch.Tensor) -> torch.Tensor:
        """Cached (B, T', C, h, w) latents get the same 1.5 padding as fresh ones."""
        return pad_latent_frames(latents, self.patch_size_t, dim=1)

    def encode_first_frame(self, image: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        """Scaled VAE sample of the first frame alone (B, C, h, w), as the pipeline's `image_latents`."""
        dist = self.vae.encode(image[:, :, None].to(self.vae.dtype)).latent_dist
        lat = dist.mean + dist.std * _randn(tuple(dist.mean.shape), generator, dist.mean)
        return lat[:, :, 0] * self._latent_scale()

    def training_first_frame(self, image: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        """With `image_noise` (CogVideoX I2V fine-tuning): the first frame + sigma N(0, 1) before encoding,
        log sigma ~ N(p_mean, p_std^2) per sample."""
        noise = self.config.image_noise
        if noise is not None:
            z = torch.randn(image.shape[0], generator=generator).to(image.device, torch.float32)
            sigma = torch.exp(noise.p_mean + noise.p_std * z).view(-1, 1, 1, 1)
            image = image + sigma * _randn(tuple(image.shape), generator, image.float())
        return self.encode_first_frame(image, generator)

    def edited_condition(self, first_latent: torch.Tensor, trajectory: TrajectoryCondition,
                         vectors: LatentVectors) -> torch.Tensor:
        """The edited video with frame 0 kept and the rest average-pooled by 2 twice (49 -> 13), built
        without materialising the 49 frames, then padded in front for patch_size_t."""
        pooled = build_pooled_edited_latent(first_latent, trajectory, self.spatial_factor, vectors,
                                            temporal_factor=self.temporal_factor)
        return pad_latent_frames(pooled, self.patch_size_t, dim=0)

    def first_frame_condition(self, first_latent: torch.Tensor, num_frames: int) -> torch.Tensor:
        """The pipeline's image latent: frame 0, zeros after; for patch_size_t (1.5) the zeros are extended
        to the padded length, as the pipeline builds `[img, 0, 0, ...]`."""
        self.check_num_frames(num_frames)
        n = self.latent_frames(num_frames)
        if self.patch_size_t:
            n += (-n) % self.patch_size_t
        cond = torch.zeros(n, *first_latent.shape, dtype=first_latent.dtype, device=first_latent.device)
        cond[0] = first_latent
        return cond

    def _max_text_len(self) -> int:
        return int(self.config.max_sequence_length or self.transformer.config.max_text_seq_length)

    def _run_text_encoder(self, prompts: list[str]) -> torch.Tensor:
        """T5 on the device it is on (the GPU, or the CPU once the text cache covers the data)."""
        ids = self.tokenizer(prompts, padding="max_length", max_length=self._max_text_len(), truncation=True,
                             add_special_tokens=True, return_tensors="pt").input_ids
        return self.text_encoder(ids.to(self.text_encoder.device))[0]

    def _encode_text(self, prompts: list[str], device: torch.device) -> torch.Tensor:
        if self.text_cache is None:
            return self._run_text_encoder(prompts).to(device)
        return self.text_cache.lookup(prompts, self._run_text_encoder, device)

    def cache_instructions(self, prompts: list[str], batch_size: int = 8) -> None:
        """Encode `prompts` (and the empty prompt, the guidance negative) into the text cache, then keep
        T5 on the CPU: training and validation need no T5 on the GPU while the cache covers their texts
        (a text it lacks is encoded on the CPU). Not under ZeRO-3, which partitions T5 like the rest."""
        if self.text_cache is None:
            return
        todo = sorted({"", *prompts} - set(self.text_cache._store))
        with torch.no_grad():
            for i in range(0, len(todo), batch_size):
                self._encode_text(todo[i: i + batch_size], torch.device("cpu"))
        strategy = self._strategy
        if not (strategy is not None and getattr(strategy, "zero_stage_3", False)):
            self.text_encoder.to("cpu")

    def encode_context(self, image: torch.Tensor, prompts: list[str], fps: torch.Tensor) -> dict[str, torch.Tensor]:
        """T5 embeddings of the instructions (B, L, D)."""
        return {"text": self._encode_text(prompts, image.device)}

    def _negative(self, like: torch.Tensor) -> torch.Tensor:
        """The empty prompt's embedding (the CFG negative), encoded once: T5 is frozen."""
        key = (like.device, like.dtype)
        if getattr(self, "_negative_cache", (None,))[0] != key:
            self._negative_cache = (key, self._encode_text([""], like.device).to(like.dtype))
        return self._negative_cache[1].expand_as(like)

    def drop_condition(self, cond: torch.Tensor, context: dict, drop: torch.Tensor) -> tuple[torch.Tensor, dict]:
        """Drop the text (empty prompt), the pipeline's guidance branch; the latent condition stays."""
        ctx = dict(context)
        if drop.any():
            ctx["text"] = torch.where(drop.view(-1, 1, 1), self._negative(context["text"]), context["text"])
        return cond, ctx

    def _rope(self, h: int, w: int, t: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor] | None:
        """The pipeline's `_prepare_rotary_positional_embeddings`, from latent sizes."""
        cfg = self.transformer.config
        if not cfg.use_rotary_positional_embeddings:
            return None
        from diffusers.models.embeddings import get_3d_rotary_pos_embed
        from diffusers.pipelines.cogvideo.pipeline_cogvideox_image2video import (
            get_resize_crop_region_for_grid,
        )

        p, p_t = cfg.patch_size, cfg.patch_size_t
        gh, gw = h // p, w // p
        base_w, base_h = cfg.sample_width // p, cfg.sample_height // p
        if p_t is None:
            crops = get_resize_crop_region_for_grid((gh, gw), base_w, base_h)
            return get_3d_rotary_pos_embed(embed_dim=cfg.attention_head_dim, crops_coords=crops,
                                           grid_size=(gh, gw), temporal_size=t, device=device)
        return get_3d_rotary_pos_embed(embed_dim=cfg.attention_head_dim, crops_coords=None, grid_size=(gh, gw),
                                       temporal_size=(t + p_t - 1) // p_t, grid_type="slice",
                                       max_size=(base_h, base_w), device=device)

    def _transformer(self, x: torch.Tensor, text: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        dt = self.dtype_of_denoiser
        ofs = x.new_full((1,), 2.0, dtype=dt) if self.transformer.config.ofs_embed_dim is not None else None
        return self.transformer(hidden_states=x.to(dt), encoder_hidden_states=text.to(dt), timestep=t, ofs=ofs,
                                image_rotary_emb=self._rope(x.shape[-2], x.shape[-1], x.shape[1], x.device),
                                return_dict=False)[0]

    def training_timesteps(self, b: int, generator: torch.Generator) -> torch.Tensor:
        """Training timesteps, uniform over the scheduler's `num_train_timesteps`."""
        n_train = int(self.noise_scheduler.config.num_train_timesteps)
        return torch.randint(0, n_train, (b,), generator=generator)

    def diffusion_loss(self, latents: torch.Tensor, cond: torch.Tensor, context: dict,
                       generator: torch.Generator, weights: torch.Tensor | None = None) -> torch.Tensor:
        """v-prediction MSE at uniformly drawn training timesteps (equal to CogVideoX's x0 loss / (1 - abar))."""
        latents = latents.float()
        t = self.training_timesteps(latents.shape[0], generator).to(latents.device)
        noise = _randn(tuple(latents.shape), generator, latents)
        noisy = self.noise_scheduler.add_noise(latents, noise, t)  # fp32: alphas_cumprod take the latents' dtype
        pred = self._transformer(torch.cat([noisy, cond.float()], dim=2), context["text"], t).float()
        target = self.noise_scheduler.get_velocity(latents, noise, t)
        if weights is None:
            return F.mse_loss(pred, target)
        return (weights.to(pred.device, torch.float32) * (pred - target) ** 2).mean()

    def sample_latents(self, cond: torch.Tensor, context: dict, num_frames: int, num_inference_steps: int,
                       guidance_scale: float, generator: torch.Generator,
                       progress: ProgressFn | None = None) -> torch.Tensor:
        """DPM (CogVideoXDPMScheduler, with its old x0 state) or DDIM steps, text CFG as the pipeline;
        `progress(done, total)` after each step (None: a tqdm bar on stderr)."""
        from diffusers import CogVideoXDPMScheduler

        sched = type(self.noise_scheduler).from_config(self.noise_scheduler.config)
        sched.set_timesteps(num_inference_steps, device=cond.device)
        timesteps = sched.timesteps
        latents = _randn(tuple(cond.shape), generator, cond) * sched.init_noise_sigma
        do_cfg = guidance_scale > 1.0
        text = torch.cat([self._negative(context["text"]), context["text"]]) if do_cfg else context["text"]
        cond_in = torch.cat([cond] * 2) if do_cfg else cond
        old_x0 = None
        step_done, close = denoising_progress(progress, len(timesteps))
        for i, ts in enumerate(timesteps):
            x = torch.cat([latents] * 2) if do_cfg else latents
            x = sched.scale_model_input(x, ts)
            pred = self._transformer(torch.cat([x, cond_in.to(x.dtype)], dim=2), text,
                                     ts.expand(x.shape[0])).float()
            if do_cfg:
                uncond, condp = pred.chunk(2)
                pred = uncond + guidance_scale * (condp - uncond)
            if isinstance(sched, CogVideoXDPMScheduler):
                latents, old_x0 = sched.step(pred, old_x0, ts, timesteps[i - 1] if i > 0 else None, latents,
                                             generator=generator, return_dict=False)
            else:
                latents = sched.step(pred, ts, latents, generator=generator, return_dict=False)[0]
            latents = latents.to(cond.dtype)
            step_done(i + 1, len(timesteps))
        close()
        n_latent = (num_frames - 1) // self.temporal_factor + 1
        return unpad_latent_frames(latents, n_latent, dim=1)

    def decode_latents(self, latents: torch.Tensor, num_frames: int) -> torch.Tensor:
        """(B, T', C, h, w) latents -> frames (B, T, 3, H, W) with the causal 3D VAE."""
        lat = latents.permute(0, 2, 1, 3, 4) / float(self.vae.config.scaling_factor)
        frames = self.vae.decode(lat.to(self.vae.dtype)).sample
        return frames.permute(0, 2, 1, 3, 4).float()[:, :num_frames]
