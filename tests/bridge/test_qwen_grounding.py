"""Qwen-VL grounding through the real loading and generation path, with a tiny random-initialised Qwen2-VL
(tokenizer from an in-code byte-level vocabulary) saved to and loaded from a local directory."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from md3d.data.curation.labelling.grounding import QwenGrounder, parse_boxes

TEMPLATE = (
    "{% for message in messages %}<|im_start|>{{ message['role'] }}\n"
    "{% if message['content'] is string %}{{ message['content'] }}{% else %}{% for c in message['content'] %}"
    "{% if c['type'] == 'image' %}<|vision_start|><|image_pad|><|vision_end|>"
    "{% elif c['type'] == 'text' %}{{ c['text'] }}{% endif %}{% endfor %}{% endif %}<|im_end|>\n{% endfor %}"
    "{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)
SPECIAL = ["<|endoftext|>", "<|im_start|>", "<|im_end|>", "<|vision_start|>", "<|vision_end|>", "<|image_pad|>",
           "<|video_pad|>"]


@pytest.fixture(scope="module")
def tiny_qwen(tmp_path_factory) -> Path:
    """A tiny Qwen2-VL (1 text layer, 1 vision block) with tokenizer and image processor in a folder."""
    import transformers
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers

    tok = Tokenizer(models.BPE(vocab={c: i for i, c in enumerate(pre_tokenizers.ByteLevel.alphabet())}, merges=[]))
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    tok.add_special_tokens(SPECIAL)
    tokenizer = transformers.Qwen2TokenizerFast(tokenizer_object=tok, eos_token="<|im_end|>", pad_token="<|endoftext|>")
    tokenizer.chat_template = TEMPLATE
    ids = {s: tokenizer.convert_tokens_to_ids(s) for s in SPECIAL}
    image_processor = transformers.Qwen2VLImageProcessorPil(min_pixels=28 * 28 * 4, max_pixels=28 * 28 * 16)
    config = transformers.Qwen2VLConfig(
        text_config=dict(vocab_size=len(tokenizer), hidden_size=32, intermediate_size=64, num_hidden_layers=1,
                         num_attention_heads=2, num_key_value_heads=1, max_position_embeddings=512,
                         rope_scaling={"type": "mrope", "mrope_section": [2, 3, 3]},
                         eos_token_id=ids["<|im_end|>"], pad_token_id=ids["<|endoftext|>"]),
        vision_config=dict(depth=1, embed_dim=32, hidden_size=32, num_heads=2, mlp_ratio=2, patch_size=14,
                           spatial_merge_size=2, temporal_patch_size=2, in_channels=3),
        image_token_id=ids["<|image_pad|>"], video_token_id=ids["<|video_pad|>"],
        vision_start_token_id=ids["<|vision_start|>"], vision_end_token_id=ids["<|vision_end|>"],
    )
    import torch

    torch.manual_seed(0)
    out = tmp_path_factory.mktemp("qwen_tiny")
    transformers.Qwen2VLForConditionalGeneration(config).save_pretrained(out)
    tokenizer.save_pretrained(out)
    image_processor.save_pretrained(out)
    return out


def test_qwen_grounder_loads_and_generates_through_the_real_path(tiny_qwen):
    g = QwenGrounder(tiny_qwen, max_new_tokens=6)
    image = np.random.default_rng(0).integers(0, 255, (64, 80, 3), dtype=np.uint8)
    answer, model_hw = g.generate(image, "red cup")
    assert isinstance(answer, str)
    assert model_hw[0] % 28 == 0 and model_hw[1] % 28 == 0  # Qwen's resize to whole merged patches
    assert g.generate(image, "red cup") == (answer, model_hw)  # greedy decoding is deterministic
    box = g(image, "red cup", np.array([40.0, 30.0]))
    # A random model rarely answers with a box; whatever it says is parsed into boxes inside the image.
    assert box is None or (0 <= box[0] < box[2] <= 79 and 0 <= box[1] < box[3] <= 63)
    assert all(0 <= b[0] < b[2] <= 79 for b in parse_boxes(answer, (64, 80), model_size=model_hw))
