"""Exports load in the stock diffusers pipelines and, with an unedited condition, give md3d's frames.

`StableVideoDiffusionPipeline` / `CogVideoXImageToVideoPipeline.from_pretrained(export)` read the
export's model_index.json; with `backbone.condition=first_frame` (the pipelines' own image condition)
and the same seed, their videos equal md3d's `generate` within one grey level (the pipelines round-trip the
image through PIL / numpy, x / 255 * 2 - 1 against md3d's x / 127.5 - 1, and some ops run in another order);
measured on the decoded float frames: SVD 1.6e-6, CogVideoX 1.0 6.6e-7, 1.5-style 5.4e-7 (max abs).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from md3d.models import load_backbone

from .conftest import compose_backbone, make_batch, sample_inputs

# SVD's pipeline resizes the CLIP input to 224 x 224 whatever the encoder's size: a 224-pixel tiny CLIP.
SVD_224 = ["tiny.image_encoder.image_size=224", "tiny.image_encoder.patch_size=32",
           "tiny.feature_extractor.size.shortest_edge=224", "tiny.feature_extractor.crop_size.height=224",
           "tiny.feature_extractor.crop_size.width=224"]
COG_15 = ["tiny.transformer.patch_size_t=2", "tiny.transformer.ofs_embed_dim=8"]


def _pil(image: np.ndarray):
    from PIL import Image

    return Image.fromarray(image)


def _to_uint8(frames: np.ndarray) -> np.ndarray:
    return (np.asarray(frames, np.float64) * 255).round().clip(0, 255).astype(np.uint8)


def _assert_same_video(ours: np.ndarray, theirs: np.ndarray) -> None:
    assert ours.shape == theirs.shape
    diff = np.abs(ours.astype(np.int16) - theirs.astype(np.int16))
    assert diff.max() <= 1, diff.max()
    assert (diff > 0).mean() < 0.02, (diff > 0).mean()


def _export(name: str, overrides: list[str], tmp_path):
    m = load_backbone(compose_backbone(name, ["condition=first_frame", *overrides]))
    out = m.export(tmp_path / name)
    index = json.loads((out / "model_index.json").read_text())
    assert index["_class_name"] == m.pipeline_class
    meta = json.loads((out / "md3d.json").read_text())
    assert meta["sampling"] == {"backbone": m.backbone_name, "num_frames": m.config.num_frames,
                                "height": m.config.height, "width": m.config.width, "fps": m.sampling_fps()}
    return m, out


def test_svd_export_loads_in_the_svd_pipeline_and_matches(tmp_path):
    from diffusers import StableVideoDiffusionPipeline

    m, out = _export("svd_tiny", SVD_224, tmp_path)
    c = m.config
    inputs = sample_inputs(make_batch(1, c.num_frames, c.height))
    ours = m.generate(**inputs, seed=3, num_inference_steps=3, progress=lambda d, t: None).frames
    pipe = StableVideoDiffusionPipeline.from_pretrained(out)
    pipe.set_progress_bar_config(disable=True)
    theirs = pipe(image=_pil(inputs["image"]), height=c.height, width=c.width, num_frames=c.num_frames,
                  num_inference_steps=3, min_guidance_scale=c.sampling.min_guidance_scale,
                  max_guidance_scale=c.sampling.guidance_scale, fps=int(m.sampling_fps()),
                  motion_bucket_id=c.motion_bucket_id, noise_aug_strength=c.noise_aug_strength,
                  generator=torch.Generator().manual_seed(3), output_type="np").frames[0]
    _assert_same_video(ours, _to_uint8(theirs))


@pytest.mark.parametrize("overrides", [[], COG_15], ids=["cogvideox-1.0", "cogvideox-1.5"])
def test_cogvideox_export_loads_in_the_i2v_pipeline_and_matches(overrides, tmp_path):
    from diffusers import CogVideoXImageToVideoPipeline

    m, out = _export("cogvideox_tiny", overrides, tmp_path)
    c = m.config
    inputs = sample_inputs(make_batch(1, c.num_frames, c.height))
    ours = m.generate(**inputs, seed=4, num_inference_steps=3, progress=lambda d, t: None).frames
    pipe = CogVideoXImageToVideoPipeline.from_pretrained(out)
    pipe.set_progress_bar_config(disable=True)
    theirs = pipe(image=_pil(inputs["image"]), prompt=inputs["prompt"], height=c.height, width=c.width,
                  num_frames=c.num_frames, num_inference_steps=3, guidance_scale=c.sampling.guidance_scale,
                  use_dynamic_cfg=False, max_sequence_length=m._max_text_len(),
                  generator=torch.Generator().manual_seed(4), output_type="np").frames[0]
    _assert_same_video(ours, _to_uint8(theirs))
