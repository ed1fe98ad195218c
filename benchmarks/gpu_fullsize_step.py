"""Full-size training steps on one GPU, built the way train.py builds them: LoRA CogVideoX-5B I2V at 49x480x720
and full SVD at 14x320x512.

    python benchmarks/gpu_fullsize_step.py [--steps 5] [--only cogvideox|svd] [--lora-rank 64]
    python benchmarks/gpu_fullsize_step.py --tiny      # CPU smoke: shrunk models, same code path, no GPU

Each module is made from the real backbone YAML (conf/backbone/<name>.yaml with the bridge_* experiment's
overrides: frozen_dtype bfloat16, gradient checkpointing, LoRA or full mode), so the frozen CogVideoX base is
cast to bf16 by md3d itself (its LoRA weights stay fp32) exactly as in a run, and driven through the module's
own `diffusion_loss` under bf16 autocast (Lightning's bf16-mixed) with AdamW over its trainable parameters.
The denoisers are random-initialised real architectures (no weights needed); the VAE and text encoder are
tiny stand-ins because the step starts from latents (as with cached `latents.<backbone>.npy`). Baseline row:
the same LoRA step with the frozen base left in fp32 (`frozen_dtype: null`), ratios against it. Rows print
as they finish; the step time is the median over `--steps` steps after one warm-up step.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

COGVIDEOX_5B_I2V = {
    "num_attention_heads": 48, "attention_head_dim": 64, "in_channels": 32, "out_channels": 16,
    "time_embed_dim": 512, "text_embed_dim": 4096, "num_layers": 42, "sample_width": 90, "sample_height": 60,
    "sample_frames": 49, "patch_size": 2, "temporal_compression_ratio": 4, "max_text_seq_length": 226,
    "use_rotary_positional_embeddings": True, "use_learned_positional_embeddings": True,
}
# The bridge_* experiments' backbone overrides that matter for memory.
REAL = ["pretrained=null", "frozen_dtype=bfloat16", "train.gradient_checkpointing=true"]


def _compose(name: str, overrides: list[str]) -> dict:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from md3d.models.config import register_schemas

    register_schemas()  # conf/backbone/*.yaml extend their typed configs' schemas
    with initialize_config_dir(config_dir=str(ROOT / "conf" / "backbone"), version_base="1.3"):
        return OmegaConf.to_container(compose(config_name=name, overrides=overrides), resolve=True)


def _tiny_rest(name: str) -> dict:
    """The tiny config's non-denoiser components (unused by the step, needed to build the module)."""
    from md3d.models import load_backbone

    return dict(load_backbone(_compose(name, [])).export_components())


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def _weights_gib(module: torch.nn.Module) -> float:
    return sum(p.numel() * p.element_size() for p in module.parameters()) / 2**30


def _step_stats(module, latents, cond, context, steps: int) -> tuple[float, float]:
    """Median step time (s) and peak CUDA memory (GiB; nan on CPU) of `steps` steps after a warm-up."""
    dev = latents.device
    opt = module.configure_optimizers()["optimizer"]
    times = []
    if dev.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    module.train()
    for i in range(steps + 1):
        _sync(dev)
        t0 = time.perf_counter()
        with torch.autocast(dev.type, dtype=torch.bfloat16):
            loss = module.diffusion_loss(latents, cond, context, module._generator(i))
        loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)
        _sync(dev)
        if i:  # the first step includes allocator warm-up
            times.append(time.perf_counter() - t0)
    peak = torch.cuda.max_memory_allocated() / 2**30 if dev.type == "cuda" else float("nan")
    return statistics.median(times), peak


def cogvideox(steps: int, device: torch.device, tiny: bool, rank: int, frozen_bf16: bool) -> tuple:
    """LoRA on the 5B I2V transformer, 13 latent frames of 60x90 (tiny: 1 layer, 12x18)."""
    from diffusers import AutoencoderKLCogVideoX, CogVideoXTransformer3DModel

    from md3d.models.cogvideox import CogVideoXModule

    comps = _tiny_rest("cogvideox_tiny")
    comps["vae"] = AutoencoderKLCogVideoX(latent_channels=16, block_out_channels=(8,), norm_num_groups=2,
                                          down_block_types=("CogVideoXDownBlock3D",),
                                          up_block_types=("CogVideoXUpBlock3D",))
    h, w = (12, 18) if tiny else (60, 90)
    arch = {**COGVIDEOX_5B_I2V, "sample_height": h, "sample_width": w, **({"num_layers": 1} if tiny else {})}
    comps["transformer"] = CogVideoXTransformer3DModel(**arch)  # fp32, as from_pretrained gives it
    overrides = [*REAL, "train.mode=lora", f"train.lora_rank={rank}", f"train.lora_alpha={rank}"]  # + image noise
    if not frozen_bf16:
        overrides.append("frozen_dtype=null")
    m = CogVideoXModule(_compose("cogvideox", overrides), components=comps).to(device)
    lat = torch.randn(1, 13, 16, h, w, device=device)
    cond = torch.randn_like(lat)
    ctx = {"text": torch.randn(1, 226, 4096, device=device)}
    n_train = sum(p.numel() for p in m.parameters() if p.requires_grad)
    base = "bf16" if frozen_bf16 else "fp32 (baseline)"
    return (f"CogVideoX-5B I2V LoRA r{rank}, base {base}", *_step_stats(m, lat, cond, ctx, steps),
            _weights_gib(m.transformer), n_train)


def svd(steps: int, device: torch.device, tiny: bool) -> tuple:
    """Full fine-tuning of SVD's UNet (its default architecture), 14 frames of 40x64 latents."""
    from diffusers import UNetSpatioTemporalConditionModel

    from md3d.models.svd import SVDModule

    comps = _tiny_rest("svd_tiny")
    small = {"block_out_channels": (32, 32), "num_attention_heads": (2, 2), "layers_per_block": 1,
             "cross_attention_dim": 16, "down_block_types": ("CrossAttnDownBlockSpatioTemporal",
                                                             "DownBlockSpatioTemporal"),
             "up_block_types": ("UpBlockSpatioTemporal", "CrossAttnUpBlockSpatioTemporal")} if tiny else {}
    comps["unet"] = UNetSpatioTemporalConditionModel(in_channels=8, out_channels=4, num_frames=25, **small)
    m = SVDModule(_compose("svd", [*REAL, "train.mode=full"]), components=comps).to(device)
    lat = torch.randn(1, 14, 4, *((8, 8) if tiny else (40, 64)), device=device)
    cond = torch.randn_like(lat)
    ctx = {"image_embeds": torch.randn(1, 1, 16 if tiny else 1024, device=device),
           "added_time_ids": torch.tensor([[4.0, 127.0, 0.02]], device=device)}
    n_train = sum(p.numel() for p in m.parameters() if p.requires_grad)
    return ("SVD UNet, full, 14x320x512", *_step_stats(m, lat, cond, ctx, steps), _weights_gib(m.unet), n_train)


def main() -> None:
    """Run the selected steps, printing one table row per model as it finishes."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--only", choices=["cogvideox", "svd"], default=None)
    ap.add_argument("--device", default=None, help="cuda (default) or cpu (with --tiny)")
    ap.add_argument("--lora-rank", type=int, default=64, help="64: cogvideox-factory's ~20.8 GB anchor")
    ap.add_argument("--tiny", action="store_true", help="shrunk models on the CPU: a code-path check only")
    args = ap.parse_args()
    device = torch.device(args.device or ("cpu" if args.tiny else "cuda"))
    if device.type == "cuda" and not torch.cuda.is_available():
        print("error: gpu_fullsize_step.py needs a CUDA GPU (or --tiny for the CPU code-path check)", file=sys.stderr)
        raise SystemExit(2)
    if device.type == "cpu" and not args.tiny:
        print("error: full-size models on the CPU would take hours; add --tiny", file=sys.stderr)
        raise SystemExit(2)
    card = torch.cuda.get_device_name() if device.type == "cuda" else "CPU, shrunk models (not a measurement)"
    print(f"{card}; bf16 autocast + gradient checkpointing, batch 1, median of {args.steps} steps", flush=True)
    print(f"{'model':<46}{'s/step':>9}{'ratio':>7}{'peak GiB':>10}{'ratio':>7}{'denoiser GiB':>14}{'trainable':>14}",
          flush=True)
    jobs = []
    if args.only in (None, "cogvideox"):
        jobs += [lambda: cogvideox(args.steps, device, args.tiny, args.lora_rank, False),
                 lambda: cogvideox(args.steps, device, args.tiny, args.lora_rank, True)]
    if args.only in (None, "svd"):
        jobs.append(lambda: svd(args.steps, device, args.tiny))
    baseline = None
    for job in jobs:
        name, t, mem, weights, n = job()
        if baseline is None and "baseline" in name:
            baseline = (t, mem)
        ratio_t = f"{t / baseline[0]:.2f}" if baseline and name.startswith("CogVideoX") else "-"
        ratio_m = f"{mem / baseline[1]:.2f}" if baseline and name.startswith("CogVideoX") and mem == mem else "-"
        print(f"{name:<46}{t:>9.2f}{ratio_t:>7}{mem:>10.1f}{ratio_m:>7}{weights:>14.2f}{n:>14,}", flush=True)
        if device.type == "cuda":
            torch.cuda.empty_cache()


if __name__ == "__main__":
    main()
