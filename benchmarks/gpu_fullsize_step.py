"""Full-size training steps on one GPU: LoRA CogVideoX-5B I2V at 49x480x720 and full SVD at 14x320x512.

    python benchmarks/gpu_fullsize_step.py [--steps 5] [--only cogvideox|svd]
    python benchmarks/gpu_fullsize_step.py --device cpu --layers 1 --steps 1   # code-path check, no GPU

Random-initialised denoisers with the real architectures (no weights needed), bf16 autocast and gradient
checkpointing, driven through the md3d modules' own `diffusion_loss` (the edited-latent channel concat,
v-prediction / EDM) with AdamW. The VAE and text encoder are tiny stand-ins: the step starts from latents
(as with cached `latents.<backbone>.npy`), so the numbers are the denoiser's step. Prints the median step
time and the peak CUDA memory per model; record them in docs/benchmarks.md with the card's name.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "models"))

COGVIDEOX_5B_I2V = {
    "num_attention_heads": 48, "attention_head_dim": 64, "in_channels": 32, "out_channels": 16,
    "time_embed_dim": 512, "text_embed_dim": 4096, "num_layers": 42, "sample_width": 90, "sample_height": 60,
    "sample_frames": 49, "patch_size": 2, "temporal_compression_ratio": 4, "max_text_seq_length": 226,
    "use_rotary_positional_embeddings": True, "use_learned_positional_embeddings": True,
}


def _tiny_rest(name: str) -> dict:
    """The tiny config's non-denoiser components (unused by the step, needed to build the module)."""
    from conftest import compose_backbone

    from md3d.models import load_backbone

    return {k: v for k, v in load_backbone(compose_backbone(name)).export_components().items()}


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def _step_stats(module, latents, cond, context, steps: int) -> tuple[float, float]:
    dev = latents.device
    opt = torch.optim.AdamW([p for p in module.parameters() if p.requires_grad], lr=1e-5)
    times = []
    if dev.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    for i in range(steps + 1):
        _sync(dev)
        t0 = time.perf_counter()
        with torch.autocast(dev.type, dtype=torch.bfloat16):
            loss = module.diffusion_loss(latents, cond, context, torch.Generator().manual_seed(i))
        loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)
        _sync(dev)
        if i:  # the first step includes allocator warm-up
            times.append(time.perf_counter() - t0)
    peak = torch.cuda.max_memory_allocated() / 2**30 if dev.type == "cuda" else float("nan")
    return statistics.median(times), peak


def cogvideox(steps: int, device: torch.device, layers: int | None) -> tuple[str, float, float, int]:
    """LoRA rank 128 on the 5B I2V transformer, 13 latent frames of 60x90."""
    from diffusers import AutoencoderKLCogVideoX, CogVideoXTransformer3DModel

    from md3d.models.cogvideox import CogVideoXModule

    comps = _tiny_rest("cogvideox_tiny")
    comps["vae"] = AutoencoderKLCogVideoX(latent_channels=16, block_out_channels=(8,), norm_num_groups=2,
                                          down_block_types=("CogVideoXDownBlock3D",),
                                          up_block_types=("CogVideoXUpBlock3D",))
    h, w = (12, 18) if layers else (60, 90)  # shrunk check: small latent grid too (CPU attention is slow)
    arch = {**COGVIDEOX_5B_I2V, "sample_height": h, "sample_width": w, **({"num_layers": layers} if layers else {})}
    comps["transformer"] = CogVideoXTransformer3DModel(**arch).to(torch.bfloat16)
    cfg = {"name": "cogvideox", "height": 480, "width": 720, "num_frames": 49,
           "train": {"mode": "lora", "lora_rank": 128, "lora_alpha": 128, "gradient_checkpointing": True}}
    m = CogVideoXModule(cfg, components=comps).to(device)
    m.train()
    lat = torch.randn(1, 13, 16, h, w, device=device)
    cond = torch.randn_like(lat)
    ctx = {"text": torch.randn(1, 226, 4096, device=device, dtype=torch.bfloat16)}
    n_train = sum(p.numel() for p in m.parameters() if p.requires_grad)
    return ("CogVideoX-5B I2V, LoRA r128, 49x480x720", *_step_stats(m, lat, cond, ctx, steps), n_train)


def svd(steps: int, device: torch.device, layers: int | None) -> tuple[str, float, float, int]:
    """Full fine-tuning of SVD's UNet (its default architecture), 14 frames of 40x64 latents."""
    from diffusers import UNetSpatioTemporalConditionModel

    from md3d.models.svd import SVDModule

    comps = _tiny_rest("svd_tiny")
    small = {"block_out_channels": (32, 32), "num_attention_heads": (2, 2), "layers_per_block": 1,
             "down_block_types": ("CrossAttnDownBlockSpatioTemporal", "DownBlockSpatioTemporal"),
             "up_block_types": ("UpBlockSpatioTemporal", "CrossAttnUpBlockSpatioTemporal")} if layers else {}
    comps["unet"] = UNetSpatioTemporalConditionModel(in_channels=8, out_channels=4, num_frames=25, **small)
    cfg = {"name": "svd", "height": 320, "width": 512, "num_frames": 14,
           "train": {"mode": "full", "gradient_checkpointing": True}}
    m = SVDModule(cfg, components=comps).to(device)
    m.train()
    lat = torch.randn(1, 14, 4, *((8, 8) if layers else (40, 64)), device=device)
    cond = torch.randn_like(lat)
    ctx = {"image_embeds": torch.randn(1, 1, 1024, device=device),
           "added_time_ids": torch.tensor([[4.0, 127.0, 0.02]], device=device)}
    n_train = sum(p.numel() for p in m.parameters() if p.requires_grad)
    return ("SVD UNet, full, 14x320x512", *_step_stats(m, lat, cond, ctx, steps), n_train)


def main() -> None:
    """Run the selected steps and print a table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--only", choices=["cogvideox", "svd"], default=None)
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--layers", type=int, default=None, help="shrink the models (code-path check only)")
    args = ap.parse_args()
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit("error: gpu_fullsize_step.py needs a CUDA GPU (or --device cpu --layers 1 to check)")
    rows = []
    for name, fn in (("cogvideox", cogvideox), ("svd", svd)):
        if args.only in (None, name):
            rows.append(fn(args.steps, device, args.layers))
            if device.type == "cuda":
                torch.cuda.empty_cache()
    card = torch.cuda.get_device_name() if device.type == "cuda" else "CPU (shrunk models: not a measurement)"
    print(f"\n{card}, bf16 autocast + gradient checkpointing, batch 1")
    print(f"{'model':<42}{'s/step':>9}{'peak GiB':>10}{'trainable':>14}")
    for name, t, mem, n in rows:
        print(f"{name:<42}{t:>9.2f}{mem:>10.1f}{n:>14,}")


if __name__ == "__main__":
    main()
