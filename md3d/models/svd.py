"""Stable Video Diffusion backbone: EDM training and Euler sampling with the edited latent in the 8 input channels."""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F

from md3d.errors import InputError
from md3d.models.base import ProgressFn, VideoBackboneModule, denoising_progress
from md3d.models.components import SVD_COMPONENTS, SVD_TEXT_COMPONENTS
from md3d.models.edm import edm_loss_weight, edm_preconditioning, sample_lognormal_sigmas


def _randn(shape: tuple[int, ...], generator: torch.Generator | None, like: torch.Tensor) -> torch.Tensor:
    return torch.randn(shape, generator=generator).to(device=like.device, dtype=like.dtype)


class SVDModule(VideoBackboneModule):
    """UNetSpatioTemporalConditionModel + AutoencoderKLTemporalDecoder + CLIP image encoder (as SVD's pipeline).

    The UNet input is `cat([c_in * noisy_latents, condition], dim=2)` where the condition is the edited
    latent video built from the VAE mode of the noise-augmented first frame (unscaled, as the pipeline's
    image latent); `added_time_ids = [fps - 1, motion_bucket_id, noise_aug_strength]`.
    """

    backbone_name = "svd"
    component_classes = SVD_COMPONENTS
    denoiser_name = "unet"
    temporal_patterns = ("temporal_transformer_blocks", "temporal_res_block", "time_mixer", "time_pos_embed")
    pipeline_class = "StableVideoDiffusionPipeline"
    pipeline_components = ("feature_extractor", "image_encoder", "scheduler", "unet", "vae")

    @property
    def text_conditioning(self) -> bool:
        """Whether the instruction is encoded by a CLIP text tower as a second cross-attention token."""
        return bool(self.config.text_conditioning)

    def component_spec(self) -> dict[str, str]:
        """SVD's components, plus CLIP's text tower and tokenizer with text_conditioning."""
        return {**SVD_COMPONENTS, **(SVD_TEXT_COMPONENTS if self.text_conditioning else {})}

    def setup_components(self, components: dict[str, Any]) -> None:
        """UNet, VAE, CLIP vision tower and its image processor (for the normalisation constants)."""
        self.unet = components["unet"]
        self.vae = components["vae"]
        self.image_encoder = components["image_encoder"]
        self.feature_extractor = components["feature_extractor"]
        if self.text_conditioning:
            self.text_encoder = components["text_encoder"]
            self.tokenizer = components["tokenizer"]
            if self.text_encoder.config.projection_dim != self.unet.config.cross_attention_dim:
                raise InputError(f"text_encoder projection_dim={self.text_encoder.config.projection_dim} must equal "
                                 f"the UNet's cross_attention_dim={self.unet.config.cross_attention_dim}")
        if self.unet.config.in_channels != 2 * self.vae.config.latent_channels:
            raise InputError(f"SVD UNet in_channels={self.unet.config.in_channels} must be twice the VAE's "
                             f"latent_channels={self.vae.config.latent_channels}")

    def make_scheduler(self) -> Any:
        """EDMEulerScheduler with SVD's settings (v-prediction, sigma_data 1, c_noise = log(sigma) / 4)."""
        from diffusers import EDMEulerScheduler

        kw = {"sigma_min": 0.002, "sigma_max": 700.0, "sigma_data": 1.0, "prediction_type": "v_prediction",
              "sigma_schedule": "karras", "rho": 7.0}
        kw.update(self.config.scheduler)
        return EDMEulerScheduler(**kw)

    @property
    def spatial_factor(self) -> int:
        """2 ** (number of VAE blocks - 1)."""
        return 2 ** (len(self.vae.config.block_out_channels) - 1)

    @property
    def bias_unit(self) -> float:
        """The image latent is unscaled: one scaled-latent unit is 1 / scaling_factor of it."""
        return 1.0 / float(self.vae.config.scaling_factor)

    @property
    def _noise_aug(self) -> float:
        return float(self.config.noise_aug_strength)

    def _vae_encode(self, x: torch.Tensor) -> Any:
        chunk = self.config.vae_chunk
        dists = [self.vae.encode(x[i:i + chunk].to(self.vae.dtype)).latent_dist for i in range(0, len(x), chunk)]
        return dists

    def _frame_distribution(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        dists = self._vae_encode(x)
        return torch.cat([d.mean for d in dists]), torch.cat([d.std for d in dists])

    def encode_video(self, frames: torch.Tensor, generator: torch.Generator | None,
                     sample: bool = True) -> torch.Tensor:
        """Scaled VAE samples (`sample=False`: modes) of every frame: (B, T, C, h, w) (frame distributions
        cached per frame with train.cache_latents; the noise is drawn per `vae_chunk` frames either way)."""
        b, t = frames.shape[:2]
        mean, std = self.vae_distribution(frames.flatten(0, 1), self._frame_distribution)
        if not sample:
            return (mean * self.vae.config.scaling_factor).unflatten(0, (b, t))
        chunk = self.config.vae_chunk
        lat = torch.cat([m + s * _randn(tuple(m.shape), generator, m)
                         for m, s in zip(mean.split(chunk), std.split(chunk), strict=True)])
        return (lat * self.vae.config.scaling_factor).unflatten(0, (b, t))

    def encode_first_frame(self, image: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        """VAE mode of the noise-augmented first frame, unscaled (the pipeline's `image_latents`)."""
        noisy = image + self._noise_aug * _randn(tuple(image.shape), generator, image)
        return torch.cat([d.mode() for d in self._vae_encode(noisy)])

    def encode_context(self, image: torch.Tensor, prompts: list[str], fps: torch.Tensor) -> dict[str, torch.Tensor]:
        """CLIP image embedding (B, 1, D) of the first frame (+ the instruction's CLIP text embedding as a
        second token with text_conditioning) and added_time_ids (B, 3)."""
        size = int(self.image_encoder.config.image_size)
        if self.config.clip_resize == "pipeline":  # the pipeline's resize of the [-1, 1] image
            from diffusers.pipelines.stable_video_diffusion.pipeline_stable_video_diffusion import (
                _resize_with_antialiasing,
            )

            x = _resize_with_antialiasing(image.float(), (size, size))
        else:  # exports before format 2
            x = F.interpolate(image.float(), size=(size, size), mode="bicubic", align_corners=True, antialias=True)
        x = (x + 1.0) / 2.0
        mean = torch.tensor(self.feature_extractor.image_mean, device=x.device).view(1, 3, 1, 1)
        std = torch.tensor(self.feature_extractor.image_std, device=x.device).view(1, 3, 1, 1)
        dtype = next(self.image_encoder.parameters()).dtype
        emb = self.image_encoder(((x - mean) / std).to(dtype)).image_embeds.unsqueeze(1)
        if self.text_conditioning:
            ids = self.tokenizer(prompts, padding="max_length", truncation=True, return_tensors="pt",
                                 max_length=self.text_encoder.config.max_position_embeddings).input_ids
            text = self.text_encoder(ids.to(image.device)).text_embeds.unsqueeze(1)
            emb = torch.cat([emb, text.to(emb.dtype)], dim=1)
        motion = float(self.config.motion_bucket_id)
        ids = torch.stack([fps.float() - 1.0, torch.full_like(fps.float(), motion),
                           torch.full_like(fps.float(), self._noise_aug)], dim=1)
        return {"image_embeds": emb, "added_time_ids": ids.to(image.device)}

    def drop_condition(self, cond: torch.Tensor, context: dict, drop: torch.Tensor) -> tuple[torch.Tensor, dict]:
        """Unconditional = zero image latents and zero CLIP embedding, as the pipeline's negative branch."""
        keep = (~drop).to(cond.dtype)
        ctx = dict(context)
        ctx["image_embeds"] = context["image_embeds"] * keep.view(-1, 1, 1).to(context["image_embeds"].dtype)
        return cond * keep.view(-1, 1, 1, 1, 1), ctx

    def _unet(self, x: torch.Tensor, c_noise: torch.Tensor, context: dict) -> torch.Tensor:
        dt = self.dtype_of_denoiser
        return self.unet(x.to(dt), c_noise.to(dt), encoder_hidden_states=context["image_embeds"].to(dt),
                         added_time_ids=context["added_time_ids"].to(dt), return_dict=False)[0]

    def diffusion_loss(self, latents: torch.Tensor, cond: torch.Tensor, context: dict,
                       generator: torch.Generator, weights: torch.Tensor | None = None) -> torch.Tensor:
        """EDM: lognormal sigma, denoised = c_skip x + c_out F(c_in x, c_noise), lambda-weighted MSE."""
        sd = float(self.noise_scheduler.config.sigma_data)
        edm = self.config.edm
        b = latents.shape[0]
        sigma = sample_lognormal_sigmas(b, float(edm.p_mean), float(edm.p_std), generator).to(latents.device,
                                                                                              torch.float32)
        noise = _randn(tuple(latents.shape), generator, latents).float()
        s = sigma.view(b, 1, 1, 1, 1)
        noisy = latents.float() + s * noise
        c_skip, c_out, c_in, c_noise = edm_preconditioning(s, sd, self.noise_scheduler.config.prediction_type)
        out = self._unet(torch.cat([c_in * noisy, cond.float()], dim=2), c_noise.view(b), context).float()
        denoised = c_skip * noisy + c_out * out
        w = edm_loss_weight(s, sd)
        if weights is not None:
            w = w * weights.to(w.device, torch.float32)
        return (w * (denoised - latents.float()) ** 2).mean()

    def sample_latents(self, cond: torch.Tensor, context: dict, num_frames: int, num_inference_steps: int,
                       guidance_scale: float, generator: torch.Generator,
                       progress: ProgressFn | None = None) -> torch.Tensor:
        """EDM Euler (EDMEulerScheduler.step) with SVD's per-frame guidance ramp from min_guidance_scale;
        `progress(done, total)` after each step (None: a tqdm bar on stderr)."""
        from diffusers import EDMEulerScheduler

        sched = EDMEulerScheduler.from_config(self.noise_scheduler.config)
        sched.set_timesteps(num_inference_steps)
        b, t, c, h, w = cond.shape
        latents = _randn((b, t, c, h, w), generator, cond).float() * sched.init_noise_sigma
        min_gs = float(self.config.sampling.min_guidance_scale)
        do_cfg = guidance_scale > 1.0
        gs = torch.linspace(min_gs, guidance_scale, t, device=cond.device).view(1, t, 1, 1, 1)
        if do_cfg:
            ctx = {"image_embeds": torch.cat([torch.zeros_like(context["image_embeds"]), context["image_embeds"]]),
                   "added_time_ids": torch.cat([context["added_time_ids"]] * 2)}
            cond_in = torch.cat([torch.zeros_like(cond), cond])
        else:
            ctx, cond_in = context, cond
        step_done, close = denoising_progress(progress, len(sched.timesteps))
        for i, ts in enumerate(sched.timesteps):
            x = torch.cat([latents] * 2) if do_cfg else latents
            x = sched.scale_model_input(x, ts)
            pred = self._unet(torch.cat([x, cond_in.to(x.dtype)], dim=2),
                              ts.expand(x.shape[0]).to(cond.device), ctx).float()
            if do_cfg:
                uncond, condp = pred.chunk(2)
                pred = uncond + gs * (condp - uncond)
            latents = sched.step(pred, ts, latents).prev_sample.float()
            step_done(i + 1, len(sched.timesteps))
        close()
        return latents

    def decode_latents(self, latents: torch.Tensor, num_frames: int) -> torch.Tensor:
        """Temporal-decoder VAE in chunks of `decode_chunk` frames (null: all frames at once, the
        pipeline's default), as the pipeline."""
        chunk = self.config.decode_chunk or latents.shape[1]
        videos = []
        for video in (latents / self.vae.config.scaling_factor).to(self.vae.dtype):
            parts = [self.vae.decode(video[i:i + chunk], num_frames=len(video[i:i + chunk])).sample
                     for i in range(0, len(video), chunk)]
            videos.append(torch.cat(parts).float())
        return torch.stack(videos)
