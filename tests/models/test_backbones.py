"""Tiny SVD and CogVideoX modules: the condition they see, training, sampling, export and reload."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from md3d.errors import CheckpointError, InputError
from md3d.models import load_backbone

from .conftest import compose_backbone, make_batch, sample_inputs


def _capture_inputs(module: torch.nn.Module) -> tuple[list, object]:
    seen: list = []
    handle = module.register_forward_pre_hook(lambda m, args, kwargs: seen.append((args, kwargs)), with_kwargs=True)
    return seen, handle


def _expected_condition(m, batch, seed):
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        m.encode_video(batch["frames"], g)
        first = m.training_first_frame(batch["frames"][:, 0], g)
        return first, m.condition_from_batch(first, batch)


def test_svd_unet_sees_noisy_latents_and_the_edited_latent(svd_cfg):
    m = load_backbone(compose_backbone("svd_tiny", ["train.cond_dropout=0"]))
    batch = make_batch(2, 5, 16)
    seen, h = _capture_inputs(m.unet)
    m.compute_loss(batch, torch.Generator().manual_seed(3))
    h.remove()
    x = seen[0][0][0]
    assert x.shape == (2, 5, 8, 8, 8)  # 4 noisy + 4 condition channels
    first, cond = _expected_condition(m, batch, 3)
    torch.testing.assert_close(x[:, :, 4:], cond)
    # frame 0 is the repeated-first-frame latent of the original pipeline; later frames are edited
    torch.testing.assert_close(x[:, 0, 4:], first)
    assert not torch.allclose(x[:, -1, 4:], first)
    ids = seen[0][1]["added_time_ids"]
    torch.testing.assert_close(ids, torch.tensor([[4.0, 127.0, 0.02]] * 2))


@pytest.mark.parametrize(("extra", "latent_frames"), [([], 3), (["tiny.transformer.patch_size_t=2",
                                                               "tiny.transformer.ofs_embed_dim=8"], 4)])
@pytest.mark.slow
def test_cogvideox_transformer_sees_pooled_condition(extra, latent_frames):
    m = load_backbone(compose_backbone("cogvideox_tiny", ["train.cond_dropout=0", *extra]))
    batch = make_batch(2, 9, 32)
    seen, h = _capture_inputs(m.transformer)
    m.compute_loss(batch, torch.Generator().manual_seed(1))
    h.remove()
    kw = seen[0][1]
    x = kw["hidden_states"]
    assert x.shape == (2, latent_frames, 8, 8, 8)
    first, cond = _expected_condition(m, batch, 1)
    torch.testing.assert_close(x[:, :, 4:], cond)
    torch.testing.assert_close(x[:, -3, 4:], first)  # the first real latent frame is the image latent
    assert kw["image_rotary_emb"] is not None
    assert (kw["ofs"] is not None) == bool(extra)


@pytest.mark.parametrize(("name", "steps", "overrides"), [
    ("svd_tiny", 6, ["train.mode=full", "train.lr=1e-3"]),
    ("cogvideox_tiny", 12, ["train.lr=3e-2"]),
])
@pytest.mark.slow
def test_fixed_batch_overfits(name, steps, overrides):
    m = load_backbone(compose_backbone(name, ["train.cond_dropout=0", "train.warmup_steps=1", *overrides]))
    cfg = m.cfg
    batch = make_batch(2, cfg["num_frames"], cfg["height"])
    opt = m.configure_optimizers()["optimizer"]
    m.train()
    losses = []
    for _ in range(steps):
        loss = m.compute_loss(batch, m._generator(0))
        loss.backward()
        opt.step()
        opt.zero_grad()
        losses.append(loss.item())
    assert losses[-1] <= 0.5 * losses[0], losses


@pytest.mark.parametrize("name", ["svd_tiny", "cogvideox_tiny"])
def test_generate_export_and_reload(name, tmp_path):
    m = load_backbone(compose_backbone(name))
    cfg = m.cfg
    t = cfg["num_frames"]
    inputs = sample_inputs(make_batch(1, t, cfg["height"]))
    a = m.generate(**inputs, seed=5, num_inference_steps=2)
    assert a.frames.dtype == np.uint8 and a.frames.shape == (t, cfg["height"], cfg["width"], 3)
    lat = cfg["height"] // m.spatial_factor
    assert a.condition_masks.shape == (t, lat, lat) and a.condition_masks[1:].any()
    assert not a.condition_masks[0].any()
    np.testing.assert_array_equal(m.generate(**inputs, seed=5, num_inference_steps=2).frames, a.frames)
    assert not np.array_equal(m.generate(**inputs, seed=6, num_inference_steps=2).frames, a.frames)

    out = m.export(tmp_path / "export")
    assert (out / "md3d.json").is_file() and (out / "scheduler" / "scheduler_config.json").is_file()
    assert list((out / m.denoiser_name).glob("*.safetensors"))
    # the exported denoiser reloads in the plain diffusers class and computes the same function
    cls = type(m.denoiser)
    reloaded = cls.from_pretrained(out / m.denoiser_name).eval()
    m2 = load_backbone(compose_backbone(name), ckpt_dir=out)
    for p, q in zip(m.denoiser.state_dict().values(), reloaded.state_dict().values(), strict=True):
        torch.testing.assert_close(p, q)
    b = m2.generate(**inputs, seed=5, num_inference_steps=2)
    np.testing.assert_array_equal(b.frames, a.frames)


def test_cogvideox_rejects_frame_counts_off_the_vae_layout(cog_cfg):
    m = load_backbone(cog_cfg)
    inputs = sample_inputs(make_batch(1, 8, 32))
    with pytest.raises(InputError, match="1 \\+ 4k"):
        m.generate(**inputs, num_inference_steps=1)


def test_svd_temporal_mode_trains_only_temporal_layers():
    m = load_backbone(compose_backbone("svd_tiny", ["train.mode=temporal"]))
    train = [n for n, p in m.named_parameters() if p.requires_grad]
    assert train and all(n.startswith("unet.") for n in train)
    assert all(any(k in n for k in m.temporal_patterns) for n in train)
    assert any(not p.requires_grad for n, p in m.unet.named_parameters())


@pytest.mark.slow
def test_lora_trains_adapters_and_export_merges_them(tmp_path):
    m = load_backbone(compose_backbone("svd_tiny", ["train.mode=lora", "train.lora_rank=4", "train.lr=1e-2",
                                                    "train.cond_dropout=0"]))
    train = [n for n, p in m.named_parameters() if p.requires_grad]
    assert train and all("lora" in n for n in train)
    opt = m.configure_optimizers()["optimizer"]
    batch = make_batch(1, 5, 16)
    for i in range(2):
        m.compute_loss(batch, m._generator(i)).backward()
        opt.step()
        opt.zero_grad()
    out = m.export(tmp_path / "lora_export")
    plain = type(m.unet).from_pretrained(out / "unet").eval()
    x = torch.randn(1, 5, 8, 8, 8)
    kw = {"encoder_hidden_states": torch.randn(1, 1, 16), "added_time_ids": torch.tensor([[4.0, 127.0, 0.02]])}
    with torch.no_grad():
        want = m.unet.eval()(x, torch.tensor([0.3]), **kw).sample
        got = plain(x, torch.tensor([0.3]), **kw).sample
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5)
    assert not any("lora" in k for k in plain.state_dict())


def test_checkpoints_keep_only_trainable_weights():
    m = load_backbone(compose_backbone("svd_tiny", ["train.mode=temporal", "train.ema_decay=0.9"]))
    ckpt = {"state_dict": m.state_dict()}
    m.on_save_checkpoint(ckpt)
    trainable = {n for n, p in m.named_parameters() if p.requires_grad}
    assert set(ckpt["state_dict"]) == trainable and set(ckpt["md3d_ema"]) == trainable
    m.on_load_checkpoint(ckpt)
    assert set(ckpt["state_dict"]) == set(m.state_dict())
    ckpt["state_dict"]["unet.not_a_weight"] = torch.zeros(1)
    with pytest.raises(CheckpointError, match="unknown weights"):
        m.on_load_checkpoint(ckpt)


def test_missing_pretrained_folder_is_a_clear_error(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_backbone(compose_backbone("svd", [f"pretrained={tmp_path / 'nope'}"]))
    (tmp_path / "partial" / "unet").mkdir(parents=True)
    with pytest.raises(CheckpointError, match="lacks component folder"):
        load_backbone(compose_backbone("cogvideox", [f"pretrained={tmp_path / 'partial'}"]))
    with pytest.raises(CheckpointError, match="not an md3d export"):
        load_backbone(compose_backbone("svd_tiny"), ckpt_dir=tmp_path)


def test_svd_text_conditioning_adds_a_clip_text_token(tmp_path):
    m = load_backbone(compose_backbone("svd_tiny", ["text_conditioning=true", "train.cond_dropout=0"]))
    batch = make_batch(2, 5, 16)
    batch["instruction"] = ["pick up the red block", "open the drawer"]
    seen, h = _capture_inputs(m.unet)
    m.compute_loss(batch, torch.Generator().manual_seed(0))
    h.remove()
    ehs = seen[0][1]["encoder_hidden_states"]
    assert ehs.shape == (2, 2, 16) and not torch.allclose(ehs[0, 1], ehs[1, 1])
    inputs = sample_inputs(batch)
    a = m.generate(**inputs, seed=1, num_inference_steps=2)
    assert not np.array_equal(a.frames, m.generate(**{**inputs, "prompt": "wipe"}, seed=1,
                                                   num_inference_steps=2).frames)
    out = m.export(tmp_path / "text_export")
    assert (out / "text_encoder").is_dir() and (out / "tokenizer").is_dir()
    np.testing.assert_array_equal(load_backbone(None, ckpt_dir=out).generate(**inputs, seed=1,
                                                                            num_inference_steps=2).frames, a.frames)


@pytest.mark.parametrize("name", ["svd_tiny", "cogvideox_tiny"])
def test_cached_latents_replace_the_video_encode(name):
    from md3d.errors import DataError

    m = load_backbone(compose_backbone(name, ["train.cond_dropout=0"]))
    cfg = m.cfg
    batch = make_batch(1, cfg["num_frames"], cfg["height"])
    with torch.no_grad():
        lat = m.encode_video(batch["frames"], torch.Generator().manual_seed(0))
    if name == "cogvideox_tiny":
        assert lat.shape[1] == 3
    calls, h = _capture_inputs(m.vae.encoder)
    cached = {**batch, "latents": lat}
    loss = m.compute_loss(cached, torch.Generator().manual_seed(0))
    h.remove()
    assert torch.isfinite(loss) and len(calls) == 1  # only the first frame went through the VAE
    with pytest.raises(DataError, match="cached latents"):
        m.compute_loss({**batch, "latents": lat[:, :2]}, torch.Generator().manual_seed(0))


def test_ema_weights_are_exported(tmp_path):
    m = load_backbone(compose_backbone("svd_tiny", ["train.mode=full", "train.ema_decay=0.5",
                                                    "train.cond_dropout=0", "train.lr=1e-2"]))
    opt = m.configure_optimizers()["optimizer"]
    batch = make_batch(1, 5, 16)
    for i in range(2):
        m.compute_loss(batch, m._generator(i)).backward()
        opt.step()
        opt.zero_grad()
        m.ema.update()  # the trainer calls it once per optimizer step (tests/train/test_distributed.py)
    out = m.export(tmp_path / "ema")
    exported = type(m.unet).from_pretrained(out / "unet").state_dict()
    name = next(n for n, p in m.unet.named_parameters() if p.requires_grad)
    torch.testing.assert_close(exported[name], m.ema.shadow["unet." + name])
    assert not torch.allclose(exported[name], m.unet.state_dict()[name])


@pytest.mark.parametrize("overrides", [["sampling.sampler=ddim"],
                                       ["tiny.transformer.patch_size_t=2", "tiny.transformer.ofs_embed_dim=8"]])
def test_cogvideox_ddim_and_15_sampling(overrides):
    m = load_backbone(compose_backbone("cogvideox_tiny", overrides))
    inputs = sample_inputs(make_batch(1, 9, 32))
    a = m.generate(**inputs, seed=2, num_inference_steps=2)
    assert a.frames.shape == (9, 32, 32, 3)
    np.testing.assert_array_equal(a.frames, m.generate(**inputs, seed=2, num_inference_steps=2).frames)


def test_gradient_checkpointing_trains_the_same_gradients():
    grads = []
    for ckpt in (False, True):
        m = load_backbone(compose_backbone("svd_tiny", ["train.mode=full", f"train.gradient_checkpointing={ckpt}"]))
        m.train()
        assert m.unet.is_gradient_checkpointing == ckpt
        m.compute_loss(make_batch(1, 5, 16), m._generator(0)).backward()
        grads.append(torch.cat([p.grad.flatten() for p in m.unet.parameters() if p.grad is not None]))
    torch.testing.assert_close(grads[0], grads[1], rtol=1e-4, atol=1e-6)
