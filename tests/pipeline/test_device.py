"""Device and dtype choice: auto picks CUDA + bf16 only where CUDA exists; bad names are one clear error."""

import pytest
import torch

from md3d.errors import InputError
from md3d.pipeline.device import resolve_device, resolve_dtype


def test_auto_follows_the_machine():
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert resolve_device("auto") == expected
    assert resolve_dtype("auto", "cpu") == torch.float32
    if torch.cuda.is_available():
        assert resolve_dtype("auto", "cuda") in (torch.bfloat16, torch.float16)


def test_explicit_choices_and_errors():
    assert resolve_device("cpu") == "cpu"
    assert resolve_dtype("bf16", "cpu") == torch.bfloat16
    assert resolve_dtype("fp16", "cpu") == torch.float16
    with pytest.raises(InputError, match="dtype"):
        resolve_dtype("int3", "cpu")
    with pytest.raises(InputError, match="device"):
        resolve_device("toaster")
    if not torch.cuda.is_available():
        with pytest.raises(InputError, match="CUDA is not available"):
            resolve_device("cuda")


@pytest.mark.slow
def test_cpu_offload_hooks_leave_the_video_unchanged(user_scene):
    """cpu_offload's accelerate hooks (execution device = cpu here, cuda on a GPU) give the same frames."""
    import numpy as np

    from md3d.pipeline import stages
    from md3d.pipeline.generator import _offload, load_generator
    from md3d.pipeline.inputs import inputs_from_config
    from md3d.pipeline.settings import num_frames

    from .sample_helpers import compose_cfg, user_overrides

    cfg = compose_cfg(*user_overrides(user_scene, num_inference_steps=1))
    inputs = inputs_from_config(cfg)
    scene = stages.perceive(cfg, inputs)
    motion = stages.plan(cfg, scene, num_frames(cfg))
    module = load_generator(cfg)
    cond = stages.condition(module, inputs, scene, motion, 0.03)
    plain = stages.generate(module, cond, 1).frames
    _offload(module, "cpu")
    assert np.array_equal(stages.generate(module, cond, 1).frames, plain)
