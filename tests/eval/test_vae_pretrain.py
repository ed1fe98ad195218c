"""VAE pre-training of a tiny backbone's own VAE: reconstruction improves and the folder loads as components."""

from __future__ import annotations

import json

import numpy as np
import pytest
from omegaconf import OmegaConf

from md3d.eval.pipeline import resize_video
from md3d.models.vae_pretrain import VaePretrainConfig, pretrain_vae, run

from .disc_world import make_episode

ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]


def _tiny_svd_cfg() -> dict:
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("vae_pretrain", overrides=["backbone=svd_tiny", "data_dir=x", "out_dir=y"])
    return OmegaConf.to_container(cfg.backbone, resolve=True)


def test_pretraining_improves_heldout_reconstruction_and_sets_scaling():
    from md3d.models.components import SVD_COMPONENTS, build_tiny

    vae = build_tiny(SVD_COMPONENTS, _tiny_svd_cfg()["tiny"])["vae"]
    frames = np.stack([resize_video(make_episode(f"d-{i}", num_frames=4, seed=i).frames, (16, 16)) for i in range(4)])
    report = pretrain_vae(vae, frames, VaePretrainConfig(steps=20, batch_size=2, clip_frames=2, lr=3e-3))
    assert report["heldout_psnr_after"] > report["heldout_psnr_before"] + 3.0
    assert vae.config.scaling_factor == pytest.approx(report["scaling_factor"])
    assert not any(p.requires_grad for p in vae.parameters())


def test_run_writes_a_loadable_components_folder(tmp_path):
    shards = pytest.importorskip("md3d.data.shards", reason="data engineer's shard writer not landed")
    from md3d.models.components import SVD_COMPONENTS, load_components

    shards.write_shards([make_episode(f"d-{i}", num_frames=6, seed=i) for i in range(3)], tmp_path / "ref")
    out = run(_tiny_svd_cfg(), tmp_path / "ref", tmp_path / "vae", VaePretrainConfig(steps=3, batch_size=2,
                                                                                    clip_frames=3))
    comps = load_components(SVD_COMPONENTS, out)
    report = json.loads((out / "vae_pretrain.json").read_text())
    assert comps["vae"].config.scaling_factor == pytest.approx(report["scaling_factor"])
    assert (out / "vae_reconstruction.png").stat().st_size > 0
