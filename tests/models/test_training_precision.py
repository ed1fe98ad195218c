"""Training precision over a half-precision denoiser: the noise is added and the target built in fp32."""

from __future__ import annotations

import torch

from tests.models.conftest import compose_backbone, make_batch


def _lora_bf16_cogvideox():
    from md3d.models import load_backbone

    return load_backbone(compose_backbone("cogvideox_tiny", ["train.mode=lora", "train.lora_rank=4",
                                                             "frozen_dtype=bfloat16", "train.cond_dropout=0"]))


def test_cogvideox_small_noise_levels_reach_a_bf16_denoiser(monkeypatch):
    """At t = 0..14 the noise's share of the input is 2.9%..11%; added in bf16 (where alphas_cumprod[0]
    rounds to 1) it vanished at t = 0, 1 while the target asked for it."""
    module = _lora_bf16_cogvideox()
    assert module.dtype_of_denoiser == torch.bfloat16
    c = module.config
    steps = torch.tensor([0, 1, 5, 14])
    batch = make_batch(len(steps), c.num_frames, c.height)
    g = torch.Generator().manual_seed(0)
    x0 = torch.randn(len(steps), module.latent_frames(c.num_frames), module.vae.config.latent_channels,
                     c.height // module.spatial_factor, c.width // module.spatial_factor, generator=g)
    monkeypatch.setattr(module, "encode_video", lambda frames, gen, sample=True: x0.clone())
    monkeypatch.setattr(module, "training_timesteps", lambda b, gen: steps.clone())
    seen: dict[str, torch.Tensor] = {}

    def transformer(x, text, t):
        seen["noisy"] = x[:, :, : x0.shape[2]].double()
        return torch.zeros_like(x[:, :, : x0.shape[2]])

    monkeypatch.setattr(module, "_transformer", transformer)
    loss = module.compute_loss(batch, torch.Generator().manual_seed(1))
    abar = module.noise_scheduler.alphas_cumprod.double()[steps].view(-1, 1, 1, 1, 1)
    noise = (seen["noisy"] - abar.sqrt() * x0.double()) / (1 - abar).sqrt()
    levels = noise.flatten(1).std(dim=1)  # the noise each input carries, in units of the scheduler's level
    assert torch.allclose(levels, torch.ones_like(levels), atol=0.05), dict(zip(steps.tolist(), levels.tolist(), strict=True))
    # a zero prediction's loss is E[v^2] = abar E[eps^2] + (1 - abar) E[x0^2], about 1
    assert abs(float(loss) - 1.0) < 0.1, float(loss)


def _lora_linear(n: int, ratio: float, seed: int = 0) -> tuple[torch.nn.Module, torch.Tensor]:
    """A bf16 (n, n) linear layer with an fp32 rank-8 LoRA whose update has |dW| / |W| = ratio; and dW."""
    from peft import LoraConfig, inject_adapter_in_model

    g = torch.Generator().manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(n, n, bias=False))
    with torch.no_grad():
        net[0].weight.copy_(torch.randn(n, n, generator=g) / n**0.5)
    net = inject_adapter_in_model(LoraConfig(r=8, lora_alpha=8, target_modules=["0"]), net)
    layer = net[0]
    with torch.no_grad():
        layer.base_layer.weight.data = layer.base_layer.weight.data.to(torch.bfloat16)
        layer.lora_B["default"].weight.normal_(generator=g)
        delta = layer.get_delta_weight("default").double()
        w = layer.base_layer.weight.double()
        layer.lora_B["default"].weight.mul_(ratio * w.norm() / delta.norm())
    return net, layer.get_delta_weight("default").double()


def _lost_share(merged: torch.Tensor, base: torch.Tensor, delta: torch.Tensor) -> float:
    return float((merged.double() - (base.double() + delta)).norm() / delta.norm())


def test_lora_merges_into_an_fp32_copy_and_keeps_small_updates():
    """A merge into the bf16 base loses most of a small update (|dW|/|W| = 1e-3); the export's fp32 merge
    keeps it, and leaves the trained module as it was."""
    from md3d.models.lora_merge import merged_lora_copy

    plain, delta = _lora_linear(64, 1e-2)
    with torch.no_grad():
        plain[0].base_layer.weight.data = plain[0].base_layer.weight.data.float()  # an fp32 base on the CPU
    base = plain[0].base_layer.weight.detach().clone()
    merged = merged_lora_copy(plain)
    assert torch.equal(plain[0].base_layer.weight, base)  # the copy shares no storage with the trained layer
    assert _lost_share(merged[0].weight, base, delta) < 1e-3
    for ratio in (1e-3, 1e-2):
        net, delta = _lora_linear(256, ratio)
        base = net[0].base_layer.weight.detach().clone()
        merged = merged_lora_copy(net)
        assert isinstance(merged[0], torch.nn.Linear) and merged[0].weight.dtype == torch.float32
        assert _lost_share(merged[0].weight, base, delta) < 1e-3  # fp32 rounding only
        assert net[0].base_layer.weight.dtype == torch.bfloat16 and torch.equal(net[0].base_layer.weight, base)
        net[0].merge()  # what a merge into the bf16 base keeps
        in_place = _lost_share(net[0].base_layer.weight, base, delta)
        assert in_place > (0.5 if ratio == 1e-3 else 0.05), (ratio, in_place)


def test_lora_export_holds_the_fp32_merge_and_builds_the_components_once(tmp_path, monkeypatch):
    from md3d.models import load_backbone

    module = _lora_bf16_cogvideox()
    layers = [m for m in module.transformer.modules() if hasattr(m, "lora_B")]
    with torch.no_grad():
        for m in layers:
            m.lora_B["default"].weight.normal_(std=1e-3)  # a small trained update
    name, layer = next((n, m) for n, m in module.transformer.named_modules() if hasattr(m, "lora_B"))
    base = layer.base_layer.weight.detach().clone()
    delta = layer.get_delta_weight("default").double()
    calls = []
    build = module.export_components
    monkeypatch.setattr(module, "export_components", lambda: calls.append(1) or build())
    module.train_fps = [5.0]
    out = module.export(tmp_path / "export")
    assert len(calls) == 1  # one merged copy of the denoiser, shared by the weights and model_index.json
    exported = load_backbone(None, ckpt_dir=out).transformer
    weight = exported.get_submodule(name).weight
    assert weight.dtype == torch.float32
    assert _lost_share(weight, base, delta) < 1e-3  # fp32 rounding only
