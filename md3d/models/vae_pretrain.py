"""VAE pre-training for small backbones: the backbone's own VAE class trained as an autoencoder on frames.

A random-initialised VAE decodes to noise, so a tiny demo model first trains its VAE (reconstruction plus
a small KL term) on episode frames, sets the latent scaling factor to 1 / std of the latents (as Stable
Diffusion's was chosen), and writes every component to a diffusers-layout folder. Training the denoiser
with `backbone.pretrained=<that folder>` then keeps this VAE frozen (only the denoiser trains).

    python -m md3d.models.vae_pretrain backbone=svd_tiny data_dir=SHARDS out_dir=DIR steps=2000
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from md3d.errors import InputError

log = logging.getLogger(__name__)


@dataclass
class VaePretrainConfig:
    """Optimisation settings of the VAE pre-training."""

    steps: int = 2000
    batch_size: int = 4           # clips per step
    clip_frames: int = 5          # frames per clip (temporal decoders mix frames; CogVideoX needs 1 + 4k)
    lr: float = 1.0e-3
    kl_weight: float = 1.0e-4     # on the per-element KL, against a per-element reconstruction MSE
    l1_weight: float = 0.5        # extra L1 reconstruction term (sharper edges than MSE alone)
    seed: int = 0
    log_every: int = 50
    max_minutes: float | None = None  # stop early (and still save) after this much wall time
    holdout: float = 0.1          # fraction of episodes kept out for the reconstruction PSNR
    train_part: str = "all"       # all | decoder: fine-tune only the decoder, keeping the encoder, its latent
                                  # space and scaling factor, so denoisers trained on those latents stay valid
    region_weight: float = 1.0    # reconstruction weight of the pixels the object's and gripper's projected
                                  # spheres cover (1: every pixel alike); small moving parts are a few % of
                                  # the pixels, and their colour is what a tracker follows
    crop: int | None = None       # train on random crop x crop windows of the frames (None: whole frames); the
                                  # VAE is convolutional, so crops keep the detail at a fraction of the cost
    crop_on_parts: float = 0.0    # share of the crops centred on a random object or gripper pixel of the clip


def part_masks(ep: Any, height: int, width: int) -> np.ndarray:
    """Pixels (T, height, width) bool covered by the projected object and gripper spheres of an episode."""
    from md3d.latent_edit import TrajectoryCondition, trajectory_masks

    cond = TrajectoryCondition(K=ep.K, gripper_xyz=ep.gripper, object_xyz=ep.object, closed=ep.closed,
                               object_mask=ep.mask, object_radius=float(ep.meta["object_radius"]),
                               gripper_radius=float(ep.meta["gripper_radius"])).to_resolution(height, width)
    obj, grip = trajectory_masks(height, width, cond, 1)
    return (obj | grip).numpy()


def load_frames(shards: str | Path, height: int, width: int, max_episodes: int | None = None,
                with_masks: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Every episode's frames from shards, resized to (height, width): uint8 (E, T, H, W, 3); with
    `with_masks` also each frame's object + gripper pixels (E, T, H, W) bool (`part_masks`)."""
    from md3d.data.episodes.shards import read_episodes
    from md3d.io.video import resize_video

    clips, masks = [], []
    for ep in read_episodes(str(shards)):
        clips.append(resize_video(ep.frames, (height, width)))
        if with_masks:
            masks.append(part_masks(ep, height, width))
        if max_episodes is not None and len(clips) >= max_episodes:
            break
    if not clips:
        raise InputError(f"vae pretrain: no episodes in {shards}")
    t = min(len(c) for c in clips)
    frames = np.stack([c[:t] for c in clips])
    return (frames, np.stack([m[:t] for m in masks])) if with_masks else frames


def _is_3d(vae: Any) -> bool:
    """CogVideoX's VAE encodes (B, C, T, H, W) with causal 3D convolutions; SVD's works per frame."""
    return type(vae).__name__ == "AutoencoderKLCogVideoX"


def reconstruct(vae: Any, clips: Any, generator: Any = None, sample: bool = True) -> tuple[Any, Any, Any]:
    """Encode and decode clips (B, T, 3, H, W) in [-1, 1]; return (reconstruction, latent mean, logvar)."""
    import torch

    b, t = clips.shape[:2]
    if _is_3d(vae):
        dist = vae.encode(clips.permute(0, 2, 1, 3, 4)).latent_dist
    else:
        dist = vae.encode(clips.flatten(0, 1)).latent_dist
    z = dist.mean + dist.std * torch.randn(dist.mean.shape, generator=generator) if sample else dist.mean
    if _is_3d(vae):
        rec = vae.decode(z).sample.permute(0, 2, 1, 3, 4)
    elif type(vae).__name__ == "AutoencoderKLTemporalDecoder":
        rec = vae.decode(z, num_frames=t).sample.unflatten(0, (b, t))
    else:
        rec = vae.decode(z).sample.unflatten(0, (b, t))
    return rec[:, :t], dist.mean, dist.logvar


def vae_loss(vae: Any, clips: Any, cfg: VaePretrainConfig, generator: Any = None,
             weights: Any = None) -> tuple[Any, dict[str, float]]:
    """Reconstruction (MSE + L1) plus KL to N(0, I), each averaged per element; `weights` (B, T, 1, H, W)
    of mean 1 weight the reconstruction per pixel."""
    rec, mean, logvar = reconstruct(vae, clips, generator)
    w = 1.0 if weights is None else weights
    mse = (w * (rec - clips) ** 2).mean()
    l1 = (w * (rec - clips).abs()).mean()
    kl = 0.5 * (mean**2 + logvar.exp() - 1.0 - logvar).mean()
    loss = mse + cfg.l1_weight * l1 + cfg.kl_weight * kl
    return loss, {"mse": mse.item(), "l1": l1.item(), "kl": kl.item()}


def _to_tensor(clips: np.ndarray) -> Any:
    import torch

    return torch.from_numpy(np.ascontiguousarray(clips)).permute(0, 1, 4, 2, 3).float() / 127.5 - 1.0


def _batches(frames: np.ndarray, cfg: VaePretrainConfig, rng: np.random.Generator,
             masks: np.ndarray | None = None) -> Iterable[tuple[np.ndarray, np.ndarray | None]]:
    """Random clips of `cfg.clip_frames` frames (and their part masks), cropped with `cfg.crop`."""
    e, t = frames.shape[:2]
    n = min(cfg.clip_frames, t)
    while True:
        idx = rng.integers(0, e, cfg.batch_size)
        start = rng.integers(0, t - n + 1, cfg.batch_size)
        clips = [frames[i, s:s + n] for i, s in zip(idx, start, strict=True)]
        parts = None if masks is None else [masks[i, s:s + n] for i, s in zip(idx, start, strict=True)]
        if cfg.crop is not None:
            windows = [crop_window(frames.shape[2:4], cfg.crop, rng, None if parts is None else parts[k],
                                   cfg.crop_on_parts) for k in range(len(clips))]
            clips = [c[:, y:y + cfg.crop, x:x + cfg.crop] for c, (y, x) in zip(clips, windows, strict=True)]
            if parts is not None:
                parts = [m[:, y:y + cfg.crop, x:x + cfg.crop] for m, (y, x) in zip(parts, windows, strict=True)]
        yield np.stack(clips), None if parts is None else np.stack(parts)


def crop_window(size: tuple[int, int], crop: int, rng: np.random.Generator, parts: np.ndarray | None = None,
                on_parts: float = 0.0) -> tuple[int, int]:
    """Top-left corner (y, x) of a crop x crop window in frames of `size` (H, W): with probability `on_parts`
    centred on a random pixel of `parts` (T, H, W) (where it has one), else uniform."""
    h, w = size
    if parts is not None and on_parts > 0 and rng.random() < on_parts and parts.any():
        _, ys, xs = np.nonzero(parts)
        k = rng.integers(0, len(ys))
        return (int(np.clip(ys[k] - crop // 2, 0, h - crop)), int(np.clip(xs[k] - crop // 2, 0, w - crop)))
    return int(rng.integers(0, h - crop + 1)), int(rng.integers(0, w - crop + 1))


def pixel_weights(masks: np.ndarray, region_weight: float) -> Any:
    """(B, T, H, W) part masks -> loss weights (B, T, 1, H, W): region_weight on the parts, 1 elsewhere,
    normalised to mean 1 per clip."""
    import torch

    w = 1.0 + (float(region_weight) - 1.0) * torch.from_numpy(masks.astype(np.float32))[:, :, None]
    return w / w.mean(dim=(1, 2, 3, 4), keepdim=True)


def evaluate_reconstruction(vae: Any, frames: np.ndarray, clip_frames: int) -> dict[str, float]:
    """Mean PSNR of mode reconstructions of the first `clip_frames` of each held-out episode, and latent std."""
    import torch

    from md3d.eval.metrics import psnr

    vals, stds = [], []
    with torch.no_grad():
        for clip in frames[:, :clip_frames]:
            rec, mean, _ = reconstruct(vae, _to_tensor(clip[None]), sample=False)
            rec_u8 = ((rec[0].clamp(-1, 1) + 1) * 127.5).round().byte().permute(0, 2, 3, 1).numpy()
            vals.append(psnr(rec_u8, clip))
            stds.append(float(mean.std()))
    return {"psnr": float(np.mean(vals)), "latent_std": float(np.mean(stds))}


def decoder_parameters(vae: Any) -> list[Any]:
    """The parameters that map latents to pixels: `post_quant_conv` (where the class has one) and `decoder`."""
    parts = [getattr(vae, name) for name in ("post_quant_conv", "decoder") if getattr(vae, name, None) is not None]
    if not parts:
        raise InputError(f"vae pretrain: {type(vae).__name__} has no decoder module to fine-tune")
    return [p for m in parts for p in m.parameters()]


def lr_factor(progress: float, warmup: float = 0.05) -> float:
    """Learning-rate multiplier at training progress in [0, 1]: linear warm-up, then cosine decay to 5 %."""
    if progress < warmup:
        return max(progress / warmup, 0.01)
    return 0.05 + 0.95 * 0.5 * (1.0 + float(np.cos(np.pi * (progress - warmup) / (1.0 - warmup))))


def pretrain_vae(vae: Any, frames: np.ndarray, cfg: VaePretrainConfig, masks: np.ndarray | None = None) -> dict[str, Any]:
    """Train `vae` in place on uint8 frames (E, T, H, W, 3) (with `cfg.region_weight` != 1, `masks`
    (E, T, H, W) of the object and gripper pixels weight the loss); returns the loss history and
    held-out PSNR."""
    import torch
    from tqdm.auto import tqdm

    if frames.ndim != 5 or len(frames) < 2:
        raise InputError(f"vae pretrain: need (E >= 2, T, H, W, 3) frames, got {frames.shape}")
    if cfg.train_part not in ("all", "decoder"):
        raise InputError(f"vae pretrain: vae.train_part must be all or decoder, got {cfg.train_part!r}")
    if (cfg.region_weight != 1.0 or cfg.crop_on_parts > 0) and masks is None:
        raise InputError("vae pretrain: vae.region_weight and vae.crop_on_parts need the episodes' part masks")
    factor = 2 ** (len(vae.config.block_out_channels) - 1)
    if cfg.crop is not None and not (0 < cfg.crop <= min(frames.shape[2:4]) and cfg.crop % factor == 0):
        raise InputError(f"vae pretrain: vae.crop must be a multiple of the VAE's factor {factor} up to "
                         f"{min(frames.shape[2:4])}, got {cfg.crop}")
    rng = np.random.default_rng(cfg.seed)
    order = rng.permutation(len(frames))
    n_hold = max(1, int(round(cfg.holdout * len(frames))))
    held, train = frames[order[:n_hold]], frames[order[n_hold:]]
    uses_masks = cfg.region_weight != 1.0 or cfg.crop_on_parts > 0
    train_masks = masks[order[n_hold:]] if masks is not None and uses_masks else None
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    vae.train()
    trained = decoder_parameters(vae) if cfg.train_part == "decoder" else list(vae.parameters())
    vae.requires_grad_(False)
    for p in trained:
        p.requires_grad_(True)
    opt = torch.optim.AdamW(trained, lr=cfg.lr, weight_decay=0.0)

    history: list[dict[str, float]] = []
    before = evaluate_reconstruction(vae.eval(), held, cfg.clip_frames)
    vae.train()
    t0 = time.monotonic()
    batches = _batches(train, cfg, rng, train_masks)
    bar = tqdm(range(cfg.steps), desc="vae pretrain", unit="step")
    step = 0
    for step in bar:
        # Progress by steps or by the time budget, whichever is further: warm-up, then cosine to 5 %.
        elapsed = (time.monotonic() - t0) / (60 * cfg.max_minutes) if cfg.max_minutes else 0.0
        progress = min(1.0, max(step / max(cfg.steps, 1), elapsed))
        for group in opt.param_groups:
            group["lr"] = cfg.lr * lr_factor(progress)
        clips, part = next(batches)
        weights = None if part is None or cfg.region_weight == 1.0 else pixel_weights(part, cfg.region_weight)
        loss, parts = vae_loss(vae, _to_tensor(clips), cfg, gen, weights)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(trained, 1.0)
        opt.step()
        if step % cfg.log_every == 0 or step == cfg.steps - 1:
            history.append({"step": step, "loss": loss.item(), **parts})
            bar.set_postfix(loss=f"{loss.item():.4f}")
        if cfg.max_minutes is not None and time.monotonic() - t0 > 60 * cfg.max_minutes:
            log.warning("vae pretrain: stopping after %d steps (max_minutes=%s)", step + 1, cfg.max_minutes)
            break
    vae.eval()
    after = evaluate_reconstruction(vae, held, cfg.clip_frames)
    # Latents enter the diffusion model as z * scaling_factor: make their std 1, as SD's factor was chosen.
    # A decoder-only fine-tune keeps the latent space, so the factor the denoisers were trained with stays.
    if cfg.train_part == "all":
        vae.register_to_config(scaling_factor=float(1.0 / max(after["latent_std"], 1e-6)))
    scaling = float(vae.config.scaling_factor)
    vae.requires_grad_(False)
    return {"steps": step + 1, "seconds": time.monotonic() - t0, "history": history,
            "heldout_psnr_before": before["psnr"], "heldout_psnr_after": after["psnr"],
            "scaling_factor": scaling, "config": asdict(cfg), "episodes": {"train": len(train), "heldout": n_hold}}


def save_reconstruction_png(vae: Any, frames: np.ndarray, path: str | Path, clip_frames: int) -> Path:
    """A PNG: rows of (original, reconstruction) frames of a few episodes."""
    import torch

    from md3d.io import write_image

    rows = []
    with torch.no_grad():
        for clip in frames[:3, :clip_frames]:
            rec = reconstruct(vae, _to_tensor(clip[None]), sample=False)[0][0]
            rec_u8 = ((rec.clamp(-1, 1) + 1) * 127.5).round().byte().permute(0, 2, 3, 1).numpy()
            rows.append(np.concatenate(list(clip), axis=1))
            rows.append(np.concatenate(list(rec_u8), axis=1))
    return write_image(path, np.concatenate(rows, axis=0))


def run(backbone_cfg: Any, data_dir: str | Path, out_dir: str | Path, cfg: VaePretrainConfig,
        max_episodes: int | None = None) -> Path:
    """Build the backbone's components, pre-train its VAE, write all components to `out_dir` (diffusers layout)."""
    from md3d.models.components import build_tiny, load_components, save_components
    from md3d.models.config import backbone_config
    from md3d.models.loading import backbone_class
    from md3d.utils.atomic import atomic_dir, write_text_atomic
    from md3d.utils.plain import to_plain

    bcfg = backbone_config(to_plain(backbone_cfg))
    classes = backbone_class(bcfg.name).component_classes
    if bcfg.pretrained:
        comps = load_components(classes, bcfg.pretrained)
    elif bcfg.tiny:
        comps = build_tiny(classes, bcfg.tiny, seed=int(bcfg.tiny.get("seed", 0)))
    else:
        raise InputError("vae pretrain: the backbone config needs `tiny` settings or a `pretrained` folder")
    if cfg.region_weight != 1.0 or cfg.crop_on_parts > 0:
        frames, masks = load_frames(data_dir, bcfg.height, bcfg.width, max_episodes, with_masks=True)
    else:
        frames, masks = load_frames(data_dir, bcfg.height, bcfg.width, max_episodes), None
    report = pretrain_vae(comps["vae"], frames, cfg, masks)
    log.info("vae pretrain: held-out PSNR %.2f -> %.2f dB", report["heldout_psnr_before"],
             report["heldout_psnr_after"])
    with atomic_dir(out_dir) as tmp:
        save_components(comps, tmp)
        save_reconstruction_png(comps["vae"], frames, Path(tmp) / "vae_reconstruction.png", cfg.clip_frames)
        write_text_atomic(Path(tmp) / "vae_pretrain.json", json.dumps(report, indent=1) + "\n")
    print(f"vae pretrain: held-out PSNR {report['heldout_psnr_before']:.2f} -> "
          f"{report['heldout_psnr_after']:.2f} dB, {report['steps']} steps in {report['seconds']:.0f} s")
    print(out_dir)
    return Path(out_dir)


def _main() -> None:
    import hydra
    from omegaconf import DictConfig

    from md3d.models.config import register_schemas
    from md3d.utils.cli import reports_errors, run_hydra

    register_schemas()  # the backbone, planner and velocity groups compose against their schemas

    @hydra.main(version_base="1.3", config_path="../../conf", config_name="vae_pretrain")
    @reports_errors
    def main(cfg: DictConfig) -> None:
        from omegaconf import OmegaConf

        opts = VaePretrainConfig(**OmegaConf.to_container(cfg.vae, resolve=True))
        run(cfg.backbone, cfg.data_dir, cfg.out_dir, opts, cfg.get("max_episodes"))

    run_hydra(main)


if __name__ == "__main__":
    _main()
