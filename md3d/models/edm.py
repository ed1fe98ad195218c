"""EDM (Karras et al.) preconditioning as used by SVD (v-prediction, sigma_data = 1) and its training sigmas."""

from __future__ import annotations

import torch


def edm_preconditioning(
    sigma: torch.Tensor, sigma_data: float = 1.0, prediction_type: str = "v_prediction"
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Return (c_skip, c_out, c_in, c_noise) for noise levels `sigma` (SVD's VScalingWithEDMcNoise).

    denoised = c_skip * x + c_out * F(c_in * x, c_noise); SVD uses v-prediction (negative c_out) and
    c_noise = 0.25 log(sigma), the same formulas as diffusers' EDMEulerScheduler.
    """
    s2, d2 = sigma**2, sigma_data**2
    c_skip = d2 / (s2 + d2)
    c_out = sigma * sigma_data / (s2 + d2) ** 0.5
    if prediction_type == "v_prediction":
        c_out = -c_out
    elif prediction_type != "epsilon":
        raise ValueError(f"prediction_type must be 'epsilon' or 'v_prediction', got {prediction_type!r}")
    c_in = 1.0 / (s2 + d2) ** 0.5
    c_noise = 0.25 * torch.log(sigma)
    return c_skip, c_out, c_in, c_noise


def edm_loss_weight(sigma: torch.Tensor, sigma_data: float = 1.0) -> torch.Tensor:
    """EDM's loss weight lambda(sigma) = (sigma^2 + sigma_data^2) / (sigma * sigma_data)^2."""
    return (sigma**2 + sigma_data**2) / (sigma * sigma_data) ** 2


def sample_lognormal_sigmas(
    n: int, p_mean: float = 0.7, p_std: float = 1.6, generator: torch.Generator | None = None,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Training noise levels: log(sigma) ~ N(p_mean, p_std^2) (SVD fine-tuning uses 0.7 / 1.6)."""
    z = torch.randn(n, generator=generator, device=device if generator is None else generator.device)
    return torch.exp(p_mean + p_std * z).to(device)
