"""Modelled GPU memory of one full-size training step, per component, beside cogvideox-factory's anchor.

    python benchmarks/memory_model.py [--only cogvideox|svd] [--lora-rank R]

The modules are md3d's own (CogVideoXModule / SVDModule from conf/backbone/cogvideox.yaml and svd.yaml as
shipped: LoRA rank, frozen_dtype, gradient checkpointing, text cache), with the real architectures (CogVideoX-5B
I2V transformer, T5-XXL, the CogVideoX VAE; SVD's UNet, VAE and CLIP ViT-H) built on fake tensors (torch's
FakeTensorMode: shapes and dtypes, no memory, no weights needed). One training step is traced with torch's
memory tracker (torch.distributed._tools.mem_tracker.MemTracker) after a warm-up step, so the optimizer state
exists as in every later step: the denoiser's forward (bf16 autocast, as Lightning's bf16-mixed), backward and
AdamW step from the latents, and, each on its own, the frozen encoders' no-grad calls a step makes (the VAE on
the first frame, and T5 on the instruction unless the text cache holds it). Attention is the CPU flash kernel,
which like the GPU's keeps no (L, L) matrix. CogVideoX's step is traced with 1 and 2 of its 42 blocks and
extrapolated (every figure grows by the same amount per block). The step's peak is the resident weights plus the largest of the
phases. Rows print as they finish; the anchor row is cogvideox-factory's published figure for the same step
(CogVideoX-5B I2V, LoRA r64, 49x480x720, batch 1, gradient checkpointing, precomputed latents and embeddings).
A model, not a measurement: benchmarks/gpu_fullsize_step.py measures the step on a GPU.
"""

from __future__ import annotations

import argparse
import sys
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch.utils._python_dispatch import TorchDispatchMode

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

GIB = 2**30
ANCHOR_GB = 20.8  # cogvideox-factory README: CogVideoX-5B I2V LoRA (r64) at 49x480x720, batch 1, checkpointing
GOAL_GB = 20.0
COGVIDEOX_5B_I2V = {
    "num_attention_heads": 48, "attention_head_dim": 64, "in_channels": 32, "out_channels": 16,
    "time_embed_dim": 512, "text_embed_dim": 4096, "num_layers": 42, "sample_width": 90, "sample_height": 60,
    "sample_frames": 49, "patch_size": 2, "temporal_compression_ratio": 4, "max_text_seq_length": 226,
    "use_rotary_positional_embeddings": True, "use_learned_positional_embeddings": True,
}
T5_XXL = {"vocab_size": 32128, "d_model": 4096, "d_kv": 64, "d_ff": 10240, "num_layers": 24, "num_heads": 64,
          "feed_forward_proj": "gated-gelu", "is_encoder_decoder": False, "use_cache": False}
CLIP_VIT_H = {"hidden_size": 1280, "intermediate_size": 5120, "num_hidden_layers": 32, "num_attention_heads": 16,
              "image_size": 224, "patch_size": 14, "projection_dim": 1024, "hidden_act": "gelu"}


@dataclass
class Row:
    """One table row: a component's GiB and whether it sits on the GPU during the step."""

    name: str
    gib: float
    note: str = ""


@dataclass
class Model:
    """The rows of one backbone's step and its modelled peak."""

    title: str
    rows: list[Row] = field(default_factory=list)

    def add(self, name: str, gib: float, note: str = "") -> None:
        self.rows.append(Row(name, gib, note))
        print(f"  {name:<44}{gib:>9.2f}  {note}", flush=True)


def _compose(name: str, overrides: list[str]) -> dict:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from md3d.models.config import register_schemas

    register_schemas()  # conf/backbone/*.yaml extend their typed configs' schemas
    with initialize_config_dir(config_dir=str(ROOT / "conf" / "backbone"), version_base="1.3"):
        return OmegaConf.to_container(compose(config_name=name, overrides=overrides), resolve=True)


def _gib(tensors: list[torch.Tensor]) -> float:
    return sum(t.numel() * t.element_size() for t in tensors) / GIB


def _module_gib(module: torch.nn.Module, trainable: bool | None = None) -> float:
    return _gib([p for p in module.parameters() if trainable is None or p.requires_grad == trainable])


def _tracker() -> object:
    """torch's MemTracker, with gradient hooks only on parameters that take gradients (it puts them on
    every parameter, which fails on a frozen one)."""
    from torch.distributed._tools.mem_tracker import MemTracker, _MemRefType

    class Tracker(MemTracker):
        def _track_module_params_and_buffers(self, module: torch.nn.Module, install_grad_hooks: bool = True
                                             ) -> tuple[int, int]:
            out = super()._track_module_params_and_buffers(module, install_grad_hooks=False)
            for p in module.parameters() if install_grad_hooks else ():
                if p.requires_grad and self._param_to_grad_hook_handles.get(p) is None:
                    def hook(grad: torch.Tensor) -> None:
                        self._update_and_maybe_create_winfos(grad, _MemRefType.GRAD)

                    self._param_to_grad_hook_handles[p] = (
                        p.register_hook(hook), p.register_post_accumulate_grad_hook(lambda q: hook(q.grad)))
            return out

    return Tracker()


def fake_on_cpu(module: torch.nn.Module, mode: object) -> torch.nn.Module:
    """Replace the parameters and buffers of `module` (meta-device ones, or a few real ones such as
    new LoRA layers) by fake CPU tensors of `mode` (same shapes, dtypes and requires_grad), in place."""
    from torch._subclasses.fake_tensor import FakeTensor

    cpu = torch.device("cpu")
    for m in module.modules():
        for k, p in list(m._parameters.items()):
            if p is not None:
                fake = FakeTensor(mode, p.data.to("meta"), cpu)
                m._parameters[k] = torch.nn.Parameter(fake, requires_grad=p.requires_grad)
        for k, b in list(m._buffers.items()):
            if b is not None:
                m._buffers[k] = FakeTensor(mode, b.to("meta"), cpu)
    return module


def _trace(fn: Callable[[], None], track: tuple = ()) -> dict[str, float]:
    """Peak GiB by category (Parameter, Gradient, Optstate, Activation, Temp, Total) while `fn` runs."""
    mt = _tracker()
    if track:
        mt.track_external(*track)
    with mt:
        fn()
    peak = next(iter(mt.get_tracker_snapshot("peak").values()))
    return {(k if isinstance(k, str) else k.value): v / GIB for k, v in peak.items()}


def _step(module: torch.nn.Module, opt: torch.optim.Optimizer, latents: torch.Tensor, cond: torch.Tensor,
          context: dict) -> None:
    with torch.autocast("cpu", dtype=torch.bfloat16):
        loss = module.diffusion_loss(latents, cond, context, module._generator(0))
    loss.backward()
    opt.step()
    opt.zero_grad(set_to_none=True)


def _step_peak(module: torch.nn.Module, latents: torch.Tensor, cond: torch.Tensor, context: dict
               ) -> dict[str, float]:
    """Trace a step after a warm-up step: the peak GiB by category, and the denoiser's weights."""
    opt = module.configure_optimizers()["optimizer"]
    module.train()
    _step(module, opt, latents, cond, context)  # creates AdamW's state, as after the first step of a run
    peak = _trace(lambda: _step(module, opt, latents, cond, context), (module.denoiser, opt))
    den = module.denoiser
    return {**peak, "frozen": _module_gib(den, trainable=False), "trainable": _module_gib(den, trainable=True),
            "n_trainable": float(sum(p.numel() for p in den.parameters() if p.requires_grad))}


def _extrapolate(one: dict[str, float], two: dict[str, float], n: int) -> dict[str, float]:
    """Every figure at `n` blocks from its values at 1 and 2 blocks: weights, gradients, optimizer state
    and the checkpointed block inputs grow by the same amount per block."""
    return {k: one[k] + (n - 1) * (two[k] - one[k]) for k in one}


def _step_rows(model: Model, peak: dict[str, float], checkpointing: bool, note: str = "") -> float:
    """Add the denoiser rows of a traced (or extrapolated) step; return the step's own peak (GiB)."""
    model.add("denoiser weights, frozen", peak["frozen"])
    model.add("denoiser weights, trainable", peak["trainable"], f"{peak['n_trainable'] / 1e6:.1f} M parameters")
    model.add("gradients (peak)", peak.get("Gradient", 0.0))
    model.add("optimizer state (AdamW)", peak.get("Optstate", 0.0))
    model.add("activations + temporaries (peak)", peak.get("Activation", 0.0) + peak.get("Temp", 0.0),
              ("gradient checkpointing" if checkpointing else "") + note)
    return peak["Total"]


class LivePeak(TorchDispatchMode):
    """The peak of the bytes held by tensors created inside the mode (storages, freed when collected):
    what MemTracker counts as activations and temporaries, for calls it cannot follow (a module called
    several times in one trace, as the tiled VAE encoder is)."""

    def __init__(self) -> None:
        super().__init__()
        self.live = self.peak = 0
        self._seen: set[int] = set()

    def _release(self, key: int, nbytes: int) -> None:
        self._seen.discard(key)
        self.live -= nbytes

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):  # noqa: ANN001, ANN204 - torch's protocol
        out = func(*args, **(kwargs or {}))
        for t in torch.utils._pytree.tree_leaves(out):
            if isinstance(t, torch.Tensor):
                storage = t.untyped_storage()
                key = storage._cdata
                if key not in self._seen:
                    self._seen.add(key)
                    self.live += storage.nbytes()
                    self.peak = max(self.peak, self.live)
                    weakref.finalize(storage, self._release, key, storage.nbytes())
        return out


def _no_grad_peak(fn: Callable[[], object]) -> float:
    """The transient GiB (activations, temporaries) of a frozen encoder's no-grad call."""
    tracker = LivePeak()
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16), tracker:
        fn()
    return tracker.peak / GIB


def _row(model: Model, prefix: str) -> float:
    return sum(r.gib for r in model.rows if r.name.startswith(prefix))


def cogvideox(rank: int | None, mode: object, layers: int | None = None) -> Model:
    """CogVideoX-5B I2V with md3d's cogvideox.yaml (LoRA, bf16 base, checkpointing, text cache)."""
    from diffusers import AutoencoderKLCogVideoX, CogVideoXTransformer3DModel
    from transformers import T5Config, T5EncoderModel

    from md3d.models.cogvideox import CogVideoXModule
    from md3d.models.components import tiny_t5_tokenizer

    overrides = ["pretrained=null"] + ([f"train.lora_rank={rank}", f"train.lora_alpha={rank}"] if rank else [])
    cfg = _compose("cogvideox", overrides)
    r = cfg["train"]["lora_rank"]
    model = Model(f"CogVideoX-5B I2V, LoRA r{r}, {cfg['num_frames']}x{cfg['height']}x{cfg['width']}, batch 1")
    print(model.title, flush=True)
    h, w = cfg["height"] // 8, cfg["width"] // 8
    t = (cfg["num_frames"] - 1) // 4 + 1
    blocks = layers or COGVIDEOX_5B_I2V["num_layers"]
    peaks = []
    for n in (1, 2) if blocks > 2 else (blocks,):  # 42 traced blocks take long on fake tensors: see _extrapolate
        with torch.device("meta"):
            comps = {"transformer": CogVideoXTransformer3DModel(**{**COGVIDEOX_5B_I2V, "num_layers": n}),
                     "vae": AutoencoderKLCogVideoX(), "text_encoder": T5EncoderModel(T5Config(**T5_XXL)),
                     "tokenizer": tiny_t5_tokenizer()}
        m = CogVideoXModule(cfg, components=comps)  # its scheduler on the CPU; the new LoRA layers too, then fake
        fake_on_cpu(m, mode)
        with mode:
            lat = torch.randn(1, t, 16, h, w)
            peaks.append(_step_peak(m, lat, torch.randn_like(lat), {"text": torch.randn(1, 226, 4096)}))
    peak = _extrapolate(*peaks, blocks) if len(peaks) == 2 else peaks[0]
    note = f"; traced at 1 and 2 of {blocks} blocks, linear in blocks" if len(peaks) == 2 else ""
    step_peak = _step_rows(model, peak, bool(cfg["train"]["gradient_checkpointing"]), note)
    with mode:
        first = _no_grad_peak(lambda: m.encode_first_frame(torch.randn(1, 3, cfg["height"], cfg["width"]), None))
    vae = _vae_rows(model, m, cfg, "VAE encoder weights (first frame every step)")
    model.add("VAE first-frame encode (transient)", first)
    t5 = _module_gib(m.text_encoder)
    cached = bool(cfg["train"]["cache_text"])
    model.add("T5-XXL weights", 0.0 if cached else t5,
              f"on the CPU (train.cache_text; {t5:.2f} GiB if resident)" if cached else "resident")
    with mode:
        t5_run = 0.0 if cached else _no_grad_peak(lambda: m._encode_text(["put the cup on the plate"], "cpu"))
    model.add("T5 encode (transient)", t5_run, "cached embeddings" if cached else "")
    model.add("latent-cache entries", 0.0, "CPU memory (train.cache_latents keeps them there)")
    return _finish(model, step_peak, vae + (0.0 if cached else t5), max(first, t5_run), anchor=True)


def svd(mode: object) -> Model:
    """SVD img2vid full fine-tune with md3d's svd.yaml at 14x320x512."""
    from diffusers import AutoencoderKLTemporalDecoder, UNetSpatioTemporalConditionModel
    from transformers import CLIPImageProcessor, CLIPVisionConfig, CLIPVisionModelWithProjection

    from md3d.models.svd import SVDModule

    cfg = _compose("svd", ["pretrained=null", "train.mode=full"])
    model = Model(f"SVD img2vid, full fine-tune, {cfg['num_frames']}x{cfg['height']}x{cfg['width']}, batch 1")
    print(model.title, flush=True)
    with torch.device("meta"):
        vae = AutoencoderKLTemporalDecoder(down_block_types=("DownEncoderBlock2D",) * 4, layers_per_block=2,
                                           block_out_channels=(128, 256, 512, 512))  # SVD's (the default is tiny)
        comps = {"unet": UNetSpatioTemporalConditionModel(num_frames=25), "vae": vae,
                 "image_encoder": CLIPVisionModelWithProjection(CLIPVisionConfig(**CLIP_VIT_H)),
                 "feature_extractor": CLIPImageProcessor()}
    m = SVDModule(cfg, components=comps)
    fake_on_cpu(m, mode)
    with mode:
        lat = torch.randn(1, cfg["num_frames"], 4, cfg["height"] // 8, cfg["width"] // 8)
        ctx = {"image_embeds": torch.randn(1, 1, 1024), "added_time_ids": torch.tensor([[4.0, 127.0, 0.02]])}
        step_peak = _step_rows(model, _step_peak(m, lat, torch.randn_like(lat), ctx),
                               bool(cfg["train"]["gradient_checkpointing"]))
        first = _no_grad_peak(lambda: m.encode_first_frame(torch.randn(1, 3, cfg["height"], cfg["width"]), None))
    vae, clip = _vae_rows(model, m, cfg, "VAE encoder weights"), _module_gib(m.image_encoder)
    model.add("CLIP ViT-H image encoder weights", clip, "resident (frozen_dtype null: fp32)")
    model.add("VAE first-frame encode (transient)", first)
    return _finish(model, step_peak, vae + clip, first, anchor=False)


def _vae_rows(model: Model, module: object, cfg: dict, encoder_row: str) -> float:
    """The VAE's resident GiB: the whole VAE, or without its decoder under `train.offload_vae_decoder`
    (the decoder then waits in CPU memory and comes to the GPU only while validation videos decode)."""
    total = _module_gib(module.vae)
    if not cfg["train"]["offload_vae_decoder"]:
        model.add("VAE weights", total, "resident")
        return total
    decoder = sum(_module_gib(p) for p in module.vae_decoder_parts())
    model.add(encoder_row, total - decoder, "resident")
    model.add("VAE decoder weights", 0.0, f"on the CPU (train.offload_vae_decoder; {decoder:.2f} GiB if resident)")
    return total - decoder


def _finish(model: Model, step_peak: float, resident: float, transient: float, anchor: bool) -> Model:
    weights = _row(model, "denoiser weights") + _row(model, "optimizer")
    total = resident + max(step_peak, weights + transient)
    gb = total * GIB / 1e9
    print(f"  {'modelled step peak':<44}{total:>9.2f}  = {gb:.1f} GB", flush=True)
    if anchor:
        print(f"  {'anchor: cogvideox-factory LoRA r64':<44}{ANCHOR_GB * 1e9 / GIB:>9.2f}  = {ANCHOR_GB:.1f} GB; "
              f"goal <= {GOAL_GB:.0f} GB: {'met' if gb <= GOAL_GB else f'missed by {gb - GOAL_GB:.1f} GB'}",
              flush=True)
    return model


def main() -> None:
    """Print the table of each selected backbone as it is traced."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=["cogvideox", "svd"], default=None)
    ap.add_argument("--lora-rank", type=int, default=None, help="default: cogvideox.yaml's train.lora_rank")
    ap.add_argument("--layers", type=int, default=None, help="fewer CogVideoX blocks: a quick code-path check")
    args = ap.parse_args()
    from torch._subclasses.fake_tensor import FakeTensorMode

    print(f"modelled on fake tensors (torch {torch.__version__} MemTracker), GiB unless marked GB", flush=True)
    print(f"  {'component':<44}{'GiB':>9}  note", flush=True)
    mode = FakeTensorMode(allow_non_fake_inputs=True)
    if args.only in (None, "cogvideox"):
        cogvideox(args.lora_rank, mode, args.layers)
    if args.only in (None, "svd"):
        svd(mode)


if __name__ == "__main__":
    main()
