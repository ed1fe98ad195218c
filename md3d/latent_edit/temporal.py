"""Temporal alignment of the per-frame edited latent with a video VAE's latent time layout."""

from __future__ import annotations

import torch

from md3d.errors import InputError


def cogvideox_temporal_pool(latent: torch.Tensor, dim: int = 0, temporal_factor: int = 4) -> torch.Tensor:
    """Keep frame 0 and average-pool the remaining T-1 frames by 2, log2(factor) times (49 -> 13 for 4x).

    This mirrors the CogVideoX VAE's causal layout: the first frame alone, then one latent per 4 frames.
    """
    t = latent.shape[dim]
    steps = temporal_factor.bit_length() - 1
    if temporal_factor < 1 or 2**steps != temporal_factor:
        raise InputError(f"temporal_factor must be a power of two, got {temporal_factor}")
    if (t - 1) % temporal_factor != 0:
        raise InputError(f"CogVideoX needs 1 + {temporal_factor}k frames, got {t}")
    if t == 1:
        return latent
    rest = latent.narrow(dim, 1, t - 1)
    d = dim % latent.ndim
    for _ in range(steps):  # kernel 2, stride 2 along `dim`, as avg_pool1d
        pairs = rest.unflatten(d, (-1, 2))
        rest = torch.add(pairs.select(d + 1, 0), pairs.select(d + 1, 1)).mul_(0.5)
    return torch.cat([latent.narrow(dim, 0, 1), rest], dim=dim)


def pad_latent_frames(latent: torch.Tensor, patch_size_t: int | None, dim: int = 1) -> torch.Tensor:
    """Pad the latent frame count to a multiple of `patch_size_t` (CogVideoX 1.5) as diffusers does.

    diffusers' I2V pipeline grows the noise latent to the next multiple and drops the first
    `additional_frames` latents after denoising, so the padding goes in front, as copies of frame 0
    (the same frames `prepare_latents` prepends to the image latent). No-op when patch_size_t is None.
    """
    if not patch_size_t:
        return latent
    extra = (-latent.shape[dim]) % patch_size_t
    if extra == 0:
        return latent
    first = latent.narrow(dim, 0, 1)
    return torch.cat([first.expand(*[extra if i == dim % latent.ndim else -1 for i in range(latent.ndim)]), latent],
                     dim=dim)


def unpad_latent_frames(latent: torch.Tensor, num_latent_frames: int, dim: int = 1) -> torch.Tensor:
    """Drop the front padding added by `pad_latent_frames`, keeping the last `num_latent_frames`."""
    extra = latent.shape[dim] - num_latent_frames
    if extra < 0:
        raise InputError(f"latent has {latent.shape[dim]} frames, fewer than {num_latent_frames}")
    return latent.narrow(dim, extra, num_latent_frames)
