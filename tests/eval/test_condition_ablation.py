"""The ablation's `backbone.condition=first_frame`: the usual image-to-video condition, no trajectory."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from md3d.errors import InputError

ROOT = Path(__file__).resolve().parents[2]


def _module(backbone: str, condition: str):
    from md3d.models import load_backbone
    from tests.conftest import compose_config

    return load_backbone(compose_config("train", [f"backbone={backbone}", f"backbone.condition={condition}"]).backbone)


def _tracks(t: int):
    g = np.c_[np.linspace(-0.05, 0.05, t), np.zeros(t), np.full(t, 0.5)].astype(np.float32)
    return g, g + [0.0, 0.02, 0.0], np.arange(t) >= t // 2


def _condition(g, o, closed, mask):
    from md3d.latent_edit import TrajectoryCondition

    K = np.array([[40.0, 0, 16], [0, 40.0, 16], [0, 0, 1]])
    return TrajectoryCondition(K=K, gripper_xyz=g, object_xyz=o, closed=closed, object_mask=mask,
                               object_radius=0.02, gripper_radius=0.02)


@pytest.mark.parametrize("backbone,frames,latent_frames", [("svd_tiny", 5, 5), ("cogvideox_tiny", 9, 3)])
@pytest.mark.slow
def test_first_frame_condition_ignores_the_trajectory(backbone, frames, latent_frames):
    first = torch.randn(4, 8, 8)
    mask = torch.zeros(8, 8)
    mask[3:5, 3:5] = 1
    g, o, closed = _tracks(frames)
    plain = _module(backbone, "first_frame")
    cond = plain.condition_latent(first, _condition(g, o, closed, mask))
    assert cond.shape[0] == latent_frames
    assert torch.equal(cond[0], first)
    if backbone == "svd_tiny":  # SVD's pipeline repeats the image latent
        assert all(torch.equal(c, first) for c in cond)
    else:  # CogVideoX's pipeline zero-pads it
        assert not cond[1:].any()
    moved = plain.condition_latent(first, _condition(g[::-1].copy(), o, closed, mask))
    assert torch.equal(cond, moved)
    edited = _module(backbone, "edited").condition_latent(first, _condition(g, o, closed, mask))
    assert edited.shape == cond.shape and not torch.equal(edited, cond)


def test_unknown_condition_is_an_input_error():
    with pytest.raises(InputError, match="backbone.condition"):  # rejected when the config is validated
        _module("svd_tiny", "sideways")
