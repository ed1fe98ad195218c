"""train.offload_vae_decoder: the VAE decoder waits on the CPU during training and comes to the model's device
only while validation videos decode. Only a CPU is here, so the moves are recorded, and the videos compared."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.models.conftest import compose_backbone, make_batch, sample_inputs


def _module(name: str, offload: bool):
    """A tiny backbone; CogVideoX's text cache off, so on_fit_start needs no trainer's data."""
    from md3d.models import load_backbone

    extra = ["train.cache_text=false"] if name.startswith("cogvideox") else []
    return load_backbone(compose_backbone(name, [*extra, f"train.offload_vae_decoder={str(offload).lower()}"]))


@pytest.mark.parametrize("name", ["svd_tiny", "cogvideox_tiny"])
def test_decoder_parts_are_every_weight_the_encoder_does_not_use(name):
    module = _module(name, offload=True)
    decoder = {id(p) for part in module.vae_decoder_parts() for p in part.parameters()}
    encoder = {id(p) for p in module.vae.encoder.parameters()}
    quant = getattr(module.vae, "quant_conv", None)
    if isinstance(quant, torch.nn.Module):
        encoder |= {id(p) for p in quant.parameters()}
    assert decoder and not decoder & encoder
    assert decoder | encoder == {id(p) for p in module.vae.parameters()}


@pytest.mark.parametrize("name", ["svd_tiny", "cogvideox_tiny"])
def test_offloaded_decoder_moves_only_around_validation_videos(name, monkeypatch):
    module = _module(name, offload=True)
    moves: list[str] = []
    for part in module.vae_decoder_parts():
        original = part.to
        monkeypatch.setattr(part, "to", lambda device, _to=original: (moves.append(str(device)), _to(device))[1])
    module.on_fit_start()
    assert moves == ["cpu"] * len(module.vae_decoder_parts())
    moves.clear()
    with module.vae_decoder_on_device():
        assert moves == [str(module.device)] * len(module.vae_decoder_parts())
    assert moves[len(moves) // 2:] == ["cpu"] * len(module.vae_decoder_parts())
    moves.clear()
    module.on_fit_end()  # sampling after training finds the decoder on the model's device again
    assert moves == [str(module.device)] * len(module.vae_decoder_parts())
    moves.clear()
    with module.vae_decoder_on_device():  # no longer offloaded: nothing moves
        pass
    assert moves == []

    plain = _module(name, offload=False)
    plain.load_state_dict(module.state_dict())
    batch = make_batch(1, module.config.num_frames, module.config.height)
    module.on_fit_start()
    with module.vae_decoder_on_device():
        offloaded = module.generate(**sample_inputs(batch), seed=0, num_inference_steps=2,
                                    progress=lambda done, total: None).frames
    same = plain.generate(**sample_inputs(batch), seed=0, num_inference_steps=2,
                          progress=lambda done, total: None).frames
    np.testing.assert_array_equal(offloaded, same)
