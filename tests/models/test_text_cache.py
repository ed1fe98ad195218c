"""Instruction embeddings cached by text: the same embeddings, and no text encoder call once cached."""

from __future__ import annotations

import torch

from tests.models.conftest import compose_backbone, make_batch


def test_cached_instructions_skip_t5_and_equal_its_embeddings(tmp_path):
    from md3d.data.loading.datamodule import EpisodeDataModule
    from md3d.data.synthetic.world import ensure_synthetic_shards
    from md3d.models import load_backbone

    shards = tmp_path / "shards"
    ensure_synthetic_shards(shards, num_episodes=3, seed=0, resolution=32, num_frames=9, val_fraction=0.34)
    data = EpisodeDataModule(shards, image_size=32, num_frames=9, num_workers=0)
    texts = data.instructions()
    assert texts and all(isinstance(t, str) and t for t in texts)
    plain = load_backbone(compose_backbone("cogvideox_tiny", ["train.cache_text=false"]))
    cached = load_backbone(compose_backbone("cogvideox_tiny", ["train.cache_text=true"]))
    cached.cache_instructions(texts)
    assert cached.text_encoder.device.type == "cpu" and texts[0] in cached.text_cache and "" in cached.text_cache
    calls = []
    cached.text_encoder.register_forward_pre_hook(lambda *a: calls.append(1))
    batch = make_batch(2, 9, 32)
    batch["instruction"] = [texts[0], texts[-1]]
    ctx = cached.encode_context(batch["frames"][:, 0], batch["instruction"], batch["fps"])
    torch.testing.assert_close(ctx["text"], plain.encode_context(batch["frames"][:, 0], batch["instruction"],
                                                                 batch["fps"])["text"])
    g = torch.Generator().manual_seed(0)
    loss = cached.compute_loss(batch, g)
    assert torch.isfinite(loss) and not calls  # the negative prompt and both instructions came from the cache
