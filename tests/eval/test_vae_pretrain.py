"""VAE pre-training of a tiny backbone's own VAE: reconstruction improves and the folder loads as components."""

from __future__ import annotations

import json

import numpy as np
import pytest
from omegaconf import OmegaConf

from md3d.io.video import resize_video
from md3d.models.vae_pretrain import VaePretrainConfig, pretrain_vae, run

from .disc_world import make_episode

ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]


def _tiny_svd_cfg() -> dict:
    from tests.conftest import compose_config

    cfg = compose_config("vae_pretrain", ["backbone=svd_tiny", "data_dir=x", "out_dir=y"])
    return OmegaConf.to_container(cfg.backbone, resolve=True)


@pytest.mark.slow
def test_pretraining_improves_heldout_reconstruction_and_sets_scaling():
    from md3d.models.components import SVD_COMPONENTS, build_tiny

    vae = build_tiny(SVD_COMPONENTS, _tiny_svd_cfg()["tiny"])["vae"]
    frames = np.stack([resize_video(make_episode(f"d-{i}", num_frames=4, seed=i).frames, (16, 16)) for i in range(4)])
    report = pretrain_vae(vae, frames, VaePretrainConfig(steps=20, batch_size=2, clip_frames=2, lr=3e-3))
    assert report["heldout_psnr_after"] > report["heldout_psnr_before"] + 3.0
    assert vae.config.scaling_factor == pytest.approx(report["scaling_factor"])
    assert not any(p.requires_grad for p in vae.parameters())


def test_run_writes_a_loadable_components_folder(tmp_path):
    from md3d.data.episodes import shards
    from md3d.models.components import SVD_COMPONENTS, load_components

    shards.write_shards([make_episode(f"d-{i}", num_frames=6, seed=i) for i in range(3)], tmp_path / "ref")
    out = run(_tiny_svd_cfg(), tmp_path / "ref", tmp_path / "vae", VaePretrainConfig(steps=3, batch_size=2,
                                                                                    clip_frames=3))
    comps = load_components(SVD_COMPONENTS, out)
    report = json.loads((out / "vae_pretrain.json").read_text())
    assert comps["vae"].config.scaling_factor == pytest.approx(report["scaling_factor"])
    assert (out / "vae_reconstruction.png").stat().st_size > 0


@pytest.mark.parametrize("components", ["SVD_COMPONENTS", "COGVIDEOX_COMPONENTS"])
def test_decoder_fine_tune_keeps_the_encoder_and_its_latent_scale(components):
    """train_part=decoder changes only the decoder: latents (and so trained denoisers) stay valid."""
    import torch

    from md3d.models import components as comp_mod

    classes = getattr(comp_mod, components)
    if components == "SVD_COMPONENTS":
        tiny, size, clip = _tiny_svd_cfg()["tiny"], (16, 16), 2
    else:
        from tests.conftest import compose_config

        cfg = compose_config("vae_pretrain", ["backbone=cogvideox_tiny", "data_dir=x", "out_dir=y"])
        tiny, size, clip = OmegaConf.to_container(cfg.backbone, resolve=True)["tiny"], (16, 16), 5
    vae = comp_mod.build_tiny(classes, tiny)["vae"]
    vae.register_to_config(scaling_factor=0.37)
    frames = np.stack([resize_video(make_episode(f"d-{i}", num_frames=5, seed=i).frames, size) for i in range(4)])
    enc_before = {k: v.clone() for k, v in vae.state_dict().items() if not k.startswith(("decoder", "post_quant"))}
    dec_before = {k: v.clone() for k, v in vae.state_dict().items() if k.startswith("decoder")}
    report = pretrain_vae(vae, frames, VaePretrainConfig(steps=4, batch_size=1, clip_frames=clip, lr=3e-3,
                                                         train_part="decoder"))
    state = vae.state_dict()
    assert all(torch.equal(state[k], v) for k, v in enc_before.items())
    assert any(not torch.equal(state[k], v) for k, v in dec_before.items())
    assert vae.config.scaling_factor == pytest.approx(0.37) == pytest.approx(report["scaling_factor"])


def test_unknown_train_part_is_one_clear_error():
    from md3d.errors import InputError
    from md3d.models.components import SVD_COMPONENTS, build_tiny

    vae = build_tiny(SVD_COMPONENTS, _tiny_svd_cfg()["tiny"])["vae"]
    frames = np.zeros((2, 2, 16, 16, 3), np.uint8)
    with pytest.raises(InputError, match="train_part"):
        pretrain_vae(vae, frames, VaePretrainConfig(steps=1, batch_size=1, clip_frames=2, train_part="encoder"))


def test_region_weighted_reconstruction_weights_the_parts_pixels():
    import torch

    from md3d.errors import InputError
    from md3d.models.components import SVD_COMPONENTS, build_tiny
    from md3d.models.vae_pretrain import part_masks, pixel_weights, vae_loss

    ep = make_episode("d-0", num_frames=4, seed=0)
    masks = part_masks(ep, 16, 16)
    assert masks.shape == (4, 16, 16) and masks.any(axis=(1, 2)).all() and not masks.all()
    w = pixel_weights(masks[None], 5.0)
    torch.testing.assert_close(w.mean(), torch.tensor(1.0))
    assert w.max() / w.min() == pytest.approx(5.0)
    vae = build_tiny(SVD_COMPONENTS, _tiny_svd_cfg()["tiny"])["vae"]
    clips = torch.rand(1, 4, 3, 16, 16) * 2 - 1
    cfg = VaePretrainConfig()
    gen = lambda: torch.Generator().manual_seed(0)  # noqa: E731
    plain, _ = vae_loss(vae, clips, cfg, gen())
    ones, _ = vae_loss(vae, clips, cfg, gen(), torch.ones(1, 4, 1, 16, 16))
    weighted, _ = vae_loss(vae, clips, cfg, gen(), w)
    torch.testing.assert_close(plain, ones)
    assert weighted.item() != pytest.approx(plain.item())
    frames = np.stack([resize_video(make_episode(f"d-{i}", num_frames=4, seed=i).frames, (16, 16)) for i in range(3)])
    with pytest.raises(InputError, match="region_weight"):
        pretrain_vae(vae, frames, VaePretrainConfig(steps=1, batch_size=1, clip_frames=2, region_weight=4.0))
    all_masks = np.stack([part_masks(make_episode(f"d-{i}", num_frames=4, seed=i), 16, 16) for i in range(3)])
    report = pretrain_vae(vae, frames, VaePretrainConfig(steps=2, batch_size=1, clip_frames=2, region_weight=4.0),
                          all_masks)
    assert report["steps"] == 2 and report["config"]["region_weight"] == 4.0


def test_crops_stay_inside_the_frame_and_follow_the_parts_when_asked():
    from md3d.models.vae_pretrain import crop_window

    rng = np.random.default_rng(0)
    parts = np.zeros((3, 32, 32), bool)
    parts[1, 28, 2] = True   # one part pixel near a corner: the window is clamped into the frame around it
    for _ in range(20):
        y, x = crop_window((32, 32), 8, rng)
        assert 0 <= y <= 24 and 0 <= x <= 24
        assert crop_window((32, 32), 8, rng, parts, on_parts=1.0) == (24, 0)
    starts = {crop_window((32, 32), 8, rng, np.zeros_like(parts), on_parts=1.0) for _ in range(20)}
    assert len(starts) > 1 and all(0 <= y <= 24 and 0 <= x <= 24 for y, x in starts)   # no part pixel: uniform


def test_crop_training_runs_on_windows_and_checks_the_crop():
    from md3d.errors import InputError
    from md3d.models.components import SVD_COMPONENTS, build_tiny
    from md3d.models.vae_pretrain import _batches, part_masks

    eps = [make_episode(f"d-{i}", num_frames=4, seed=i) for i in range(3)]
    frames = np.stack([resize_video(ep.frames, (16, 16)) for ep in eps])
    masks = np.stack([part_masks(ep, 16, 16) for ep in eps])
    cfg = VaePretrainConfig(steps=2, batch_size=2, clip_frames=2, crop=8, crop_on_parts=1.0, region_weight=4.0)
    clips, parts = next(_batches(frames, cfg, np.random.default_rng(0), masks))
    assert clips.shape == (2, 2, 8, 8, 3) and parts.shape == (2, 2, 8, 8) and parts.any()
    vae = build_tiny(SVD_COMPONENTS, _tiny_svd_cfg()["tiny"])["vae"]
    report = pretrain_vae(vae, frames, cfg, masks)
    assert report["steps"] == 2 and report["config"]["crop"] == 8
    for bad in (20, 5):   # larger than the frames; not a multiple of the VAE's factor (2)
        with pytest.raises(InputError, match="crop"):
            pretrain_vae(vae, frames, VaePretrainConfig(steps=1, batch_size=1, clip_frames=2, crop=bad))
    with pytest.raises(InputError, match="crop_on_parts"):
        pretrain_vae(vae, frames, VaePretrainConfig(steps=1, batch_size=1, clip_frames=2, crop=8, crop_on_parts=0.5))
