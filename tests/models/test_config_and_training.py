"""The typed backbone config, export upgrades, per-micro-batch randomness, LoRA memory layout, progress,
DeepSpeed's checkpoint shape, and the smaller fixes (1.5 first_frame, image noise, bias units, fps)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from md3d.errors import CheckpointError, InputError
from md3d.models import load_backbone
from md3d.models.config import backbone_config, upgrade_export_config

from .conftest import compose_backbone, make_batch, sample_inputs


def _plain(name: str, overrides: list[str] | None = None) -> dict:
    from omegaconf import OmegaConf

    return OmegaConf.to_container(compose_backbone(name, overrides), resolve=True)


def test_backbone_config_rejects_unknown_and_missing_keys():
    cfg = _plain("svd_tiny")
    typed = backbone_config(cfg)
    assert typed.sampling.fps == 5.0 and typed.decode_chunk is None and typed.gripper_latent.bias_units == "scaled"
    with pytest.raises(InputError, match="unknown key.*vae_chunks"):
        backbone_config({**cfg, "vae_chunks": 4})
    with pytest.raises(InputError, match=r"backbone\.sampling: unknown key.*steps"):
        backbone_config({**cfg, "sampling": {**cfg["sampling"], "steps": 3}})
    cut = dict(cfg)
    del cut["motion_bucket_id"]
    with pytest.raises(InputError, match="missing key.*motion_bucket_id"):
        backbone_config(cut)
    with pytest.raises(InputError, match="sampler"):
        backbone_config({**_plain("cogvideox_tiny"), "sampling": {**_plain("cogvideox_tiny")["sampling"],
                                                                 "sampler": "euler"}})
    with pytest.raises(InputError, match="clip_resize"):
        load_backbone({**cfg, "clip_resize": "nearest"})


def test_v1_exports_get_the_values_they_were_trained_with():
    v1 = {k: v for k, v in _plain("svd_tiny").items() if k not in ("clip_resize", "condition")}
    v1["gripper_latent"] = {k: v for k, v in v1["gripper_latent"].items() if k != "bias_units"}
    v1["fps_default"] = 5
    up = upgrade_export_config(v1, 1)
    assert up["clip_resize"] == "bicubic" and up["gripper_latent"]["bias_units"] == "absolute"
    assert "fps_default" not in up and up["condition"] == "edited"
    backbone_config(up)
    assert upgrade_export_config(v1, 3) == v1  # current exports are taken as written


def test_exports_before_v3_keep_the_papers_condition_and_plain_loss():
    v2 = _plain("svd_tiny")
    v2.pop("object_latent")
    v2["train"] = {k: v for k, v in v2["train"].items() if k not in ("region_weight", "cache_latents")}
    up = upgrade_export_config(v2, 2)
    assert up["object_latent"] == {"source": "keep"}
    assert up["train"]["region_weight"] == 1.0 and up["train"]["cache_latents"] is False
    backbone_config(up)


@pytest.mark.parametrize("name", ["svd_tiny", "cogvideox_tiny"])
@pytest.mark.slow
def test_cached_vae_latents_give_the_uncached_losses(name):
    batch = make_batch(2, 5, 16)
    losses = []
    for cache in ("false", "true"):
        m = load_backbone(compose_backbone(name, [f"train.cache_latents={cache}"]))
        m.train()
        losses.append([m.compute_loss(batch, m._generator(0, 0, step, 0)).item() for step in range(3)])
        if cache == "true":
            per_item = 2 * 5 if name == "svd_tiny" else 2  # SVD caches frames, CogVideoX clips
            assert len(m.latent_cache) == per_item
            assert m.latent_cache.hits == 2 * per_item and m.latent_cache.misses == per_item
    np.testing.assert_allclose(losses[1], losses[0], rtol=1e-6)  # same draws; float rounding only


@pytest.mark.parametrize("name", ["svd_tiny", "cogvideox_tiny"])
def test_region_weights_up_weight_the_parts_and_one_is_the_plain_loss(name):
    batch = make_batch(2, 5, 16)
    m = load_backbone(compose_backbone(name, ["train.region_weight=1.0"]))
    lat = m.encode_video(batch["frames"], torch.Generator().manual_seed(0))
    assert m.region_weights(batch, lat.shape) is None
    m4 = load_backbone(compose_backbone(name, ["train.region_weight=4.0"]))
    w = m4.region_weights(batch, lat.shape)
    assert w.shape == (2, lat.shape[1], 1, *lat.shape[-2:])
    torch.testing.assert_close(w.mean(dim=(1, 2, 3, 4)), torch.ones(2))
    assert w.max() / w.min() == pytest.approx(4.0)  # parts vs the rest
    m4.train()
    plain = m.compute_loss(batch, m._generator(0, 0, 0, 0)).item()
    weighted = m4.compute_loss(batch, m4._generator(0, 0, 0, 0)).item()
    assert np.isfinite(weighted) and weighted != plain
    with pytest.raises(InputError, match="region_weight"):
        load_backbone(compose_backbone(name, ["train.region_weight=0"]))


def test_export_version_and_meta_are_checked(tmp_path):
    (tmp_path / "md3d.json").write_text(json.dumps({"format": "md3d-export", "version": 99, "config": {}}))
    with pytest.raises(CheckpointError, match="version 99"):
        load_backbone(None, ckpt_dir=tmp_path)
    (tmp_path / "md3d.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="not readable JSON"):
        load_backbone(None, ckpt_dir=tmp_path)


@pytest.mark.slow
def test_micro_batches_of_one_step_draw_different_but_reproducible_randomness():
    def draws(m) -> list[float]:
        m._micro = (-1, 0)
        return [float(torch.rand(1, generator=m.training_generator())) for _ in range(3)]

    m = load_backbone(compose_backbone("svd_tiny"))
    a = draws(m)
    assert len(set(a)) == 3  # micro-batches 0, 1, 2 of step 0
    assert draws(load_backbone(compose_backbone("svd_tiny"))) == a  # a resumed run replays them
    assert draws(load_backbone(compose_backbone("svd_tiny", ["seed=1"]))) != a


@pytest.mark.slow
def test_lora_keeps_the_frozen_base_in_frozen_dtype_and_trains_fp32_adapters():
    m = load_backbone(compose_backbone("cogvideox_tiny", ["train.mode=lora", "train.lora_rank=4",
                                                          "frozen_dtype=bfloat16", "train.cond_dropout=0"]))
    den = dict(m.transformer.named_parameters())
    assert {p.dtype for n, p in den.items() if "lora" in n} == {torch.float32}
    assert {p.dtype for n, p in den.items() if "lora" not in n} == {torch.bfloat16}
    assert {p.dtype for p in m.vae.parameters()} == {torch.bfloat16}
    assert all(p.requires_grad == ("lora" in n) for n, p in den.items())
    opt = m.configure_optimizers()["optimizer"]
    loss = m.compute_loss(make_batch(1, 9, 32), m._generator(0))
    loss.backward()
    assert torch.isfinite(loss)
    assert all(p.grad is not None for n, p in den.items() if "lora" in n)
    opt.step()


@pytest.mark.slow
def test_progress_is_called_after_every_denoising_step():
    for name in ("svd_tiny", "cogvideox_tiny"):
        m = load_backbone(compose_backbone(name))
        c = m.config
        calls: list[tuple[int, int]] = []
        m.generate(**sample_inputs(make_batch(1, c.num_frames, c.height)), num_inference_steps=3,
                   progress=lambda done, total, calls=calls: calls.append((done, total)))
        assert calls == [(1, 3), (2, 3), (3, 3)]


def test_generate_reports_the_editing_time_and_rejects_untyped_tracks():
    m = load_backbone(compose_backbone("svd_tiny"))
    inputs = sample_inputs(make_batch(1, 5, 16))
    res = m.generate(**inputs, num_inference_steps=1, progress=lambda d, t: None)
    assert {"edit", "encode", "denoise", "decode", "total"} <= set(res.timings)
    with pytest.raises(InputError, match="TrajectoryCondition"):
        m.generate(inputs["image"], {"gripper_xyz": np.zeros((5, 3))}, num_inference_steps=1)


@pytest.mark.slow
def test_deepspeed_client_state_without_state_dict_resumes_and_config_excludes_frozen_weights(hydra_compose):
    m = load_backbone(compose_backbone("svd_tiny", ["train.mode=temporal", "train.ema_decay=0.9"]))
    client = {"epoch": 0, "global_step": 7}  # what DeepSpeedStrategy hands to the hooks: no state_dict
    m.on_save_checkpoint(client)
    assert "state_dict" not in client and set(client["md3d_ema"]) == set(m._trainable_named())
    m.ema.shadow = {n: torch.zeros_like(s) for n, s in m.ema.shadow.items()}
    m.on_load_checkpoint(client)
    assert any(s.abs().sum() > 0 for s in m.ema.shadow.values())
    cfg = hydra_compose("train", ["trainer=deepspeed"])
    assert cfg.trainer.strategy.exclude_frozen_parameters is True and cfg.trainer.strategy.stage == 2
    deepspeed = pytest.importorskip("deepspeed")  # pip install -e .[deepspeed]
    from hydra.utils import instantiate

    strategy = instantiate(cfg.trainer.strategy)
    assert strategy.exclude_frozen_parameters and strategy.config["zero_optimization"]["stage"] == 2
    assert deepspeed.__version__


def test_cogvideox15_first_frame_condition_is_the_pipelines_image_latent():
    m = load_backbone(compose_backbone("cogvideox_tiny", ["condition=first_frame",
                                                          "tiny.transformer.patch_size_t=2",
                                                          "tiny.transformer.ofs_embed_dim=8"]))
    first = torch.randn(4, 8, 8)
    cond = m.first_frame_condition(first, 9)  # 3 latent frames, padded to 4: [img, 0, 0, 0]
    assert cond.shape[0] == 4 and torch.equal(cond[0], first) and not cond[1:].any()


def test_cogvideox_image_noise_only_in_training_and_switchable():
    image = torch.rand(2, 3, 32, 32) * 2 - 1
    on = load_backbone(compose_backbone("cogvideox_tiny"))
    off = load_backbone(compose_backbone("cogvideox_tiny", ["image_noise=null"]))
    g = lambda: torch.Generator().manual_seed(0)  # noqa: E731
    with torch.no_grad():
        plain = on.encode_first_frame(image, g())
        assert not torch.allclose(on.training_first_frame(image, g()), plain)
        torch.testing.assert_close(off.training_first_frame(image, g()), off.encode_first_frame(image, g()))


def test_gripper_bias_is_in_scaled_latent_units():
    svd = load_backbone(compose_backbone("svd_tiny"))
    cog = load_backbone(compose_backbone("cogvideox_tiny"))
    assert svd.bias_unit == pytest.approx(1 / svd.vae.config.scaling_factor)
    assert cog.bias_unit == pytest.approx(1.0)


def test_sampling_fps_null_means_the_training_fps(tmp_path):
    m = load_backbone(compose_backbone("svd_tiny", ["sampling.fps=null"]))
    with pytest.raises(InputError, match="sampling.fps"):
        m.sampling_fps()
    m.train_fps = [2.5, 2.5]
    meta = json.loads((m.export(tmp_path / "e") / "md3d.json").read_text())
    assert meta["sampling"]["fps"] == 2.5 and meta["config"]["sampling"]["fps"] == 2.5
    assert load_backbone(None, ckpt_dir=tmp_path / "e").sampling_fps() == 2.5


def test_svd_decodes_all_frames_at_once_by_default():
    m = load_backbone(compose_backbone("svd_tiny"))
    calls: list[int] = []
    h = m.vae.decoder.register_forward_pre_hook(lambda mod, args, kw: calls.append(kw.get("num_frames", 0)),
                                                with_kwargs=True)
    m.decode_latents(torch.randn(1, 5, 4, 8, 8), 5)
    h.remove()
    assert calls == [5]


def test_sampling_from_an_export_keeps_how_its_condition_was_built(tmp_path):
    m = load_backbone(compose_backbone("svd_tiny", ["gripper_latent.bias_scale=0.25", "sampling.fps=3"]))
    out = m.export(tmp_path / "e")
    yaml = compose_backbone("svd", ["sampling.num_inference_steps=7"])  # fps: null, bias_scale 0.5
    sampled = load_backbone(yaml, ckpt_dir=out)
    assert sampled.config.gripper_latent.bias_scale == 0.25  # the export's, not the YAML's
    assert sampled.config.sampling.fps == 3.0 and sampled.config.sampling.num_inference_steps == 7
    assert load_backbone(yaml, ckpt_dir=out, for_training=True).config.gripper_latent.bias_scale == 0.5


def test_an_export_records_what_it_was_trained_on(tmp_path):
    from md3d.data.episodes.schema import make_key

    m = load_backbone(compose_backbone("svd_tiny"))
    batch_keys = [make_key("synthetic", "ep-000001"), make_key("synthetic", 7)]
    m.train_sources.update(k.split("-", 1)[0] for k in batch_keys)  # what training_step collects from batch["key"]
    meta = json.loads((m.export(tmp_path / "e") / "md3d.json").read_text())
    assert meta["data"] == {"sources": ["synthetic"], "image_size": [16, 16], "num_frames": m.config.num_frames}


def test_init_from_takes_the_configs_frame_size_sampling_keeps_the_exports(tmp_path):
    m = load_backbone(compose_backbone("svd_tiny"))
    out = m.export(tmp_path / "e")
    bigger = compose_backbone("svd_tiny", ["height=32", "width=32"])
    trained = load_backbone(bigger, ckpt_dir=out, for_training=True)
    assert (trained.config.height, trained.config.width) == (32, 32)
    assert trained._prepare_image(np.zeros((16, 16, 3), np.uint8)).shape == (3, 32, 32)
    torch.testing.assert_close(trained.unet.state_dict(), m.unet.state_dict())  # the same weights
    assert load_backbone(bigger, ckpt_dir=out).config.height == 16  # sampling: the export's own size
