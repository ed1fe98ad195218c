"""Loading backbone components from a diffusers-layout folder, and building tiny random ones offline.

A pretrained folder (the Hugging Face layout: `unet/`, `vae/`, `image_encoder/`, ... one subfolder per
component) and an md3d export are read by the same `load_components`; tiny configs build random instances
of the same classes, save them with `save_pretrained` and read them back through that loader.
"""

from __future__ import annotations

import importlib
import string
from pathlib import Path
from typing import Any

import torch

from md3d.errors import CheckpointError

# Component name -> "module:Class" per backbone, in the diffusers folder layout.
SVD_COMPONENTS = {
    "unet": "diffusers:UNetSpatioTemporalConditionModel",
    "vae": "diffusers:AutoencoderKLTemporalDecoder",
    "image_encoder": "transformers:CLIPVisionModelWithProjection",
    "feature_extractor": "transformers:CLIPImageProcessor",
}
# Optional text conditioning of SVD through a CLIP text tower (projection_dim = the UNet's cross_attention_dim).
SVD_TEXT_COMPONENTS = {
    "text_encoder": "transformers:CLIPTextModelWithProjection",
    "tokenizer": "transformers:CLIPTokenizer",
}
COGVIDEOX_COMPONENTS = {
    "transformer": "diffusers:CogVideoXTransformer3DModel",
    "vae": "diffusers:AutoencoderKLCogVideoX",
    "text_encoder": "transformers:T5EncoderModel",
    "tokenizer": "transformers:T5TokenizerFast",
}


def resolve_class(spec: str) -> type:
    """Import "module:Class"."""
    module, name = spec.split(":")
    return getattr(importlib.import_module(module), name)


def load_components(classes: dict[str, str], directory: str | Path) -> dict[str, Any]:
    """Load every component from `directory/<name>` with `from_pretrained`; CheckpointError if one is absent."""
    root = Path(directory)
    if not root.is_dir():
        raise CheckpointError(f"backbone.pretrained: folder {root} does not exist (expected {', '.join(classes)})")
    missing = [n for n in classes if not (root / n).is_dir()]
    if missing:
        raise CheckpointError(f"backbone.pretrained: {root} lacks component folder(s) {', '.join(missing)}")
    out = {}
    for name, spec in classes.items():
        try:
            out[name] = resolve_class(spec).from_pretrained(root / name)
        except (OSError, ValueError, RuntimeError) as exc:
            raise CheckpointError(f"cannot load {name} from {root / name}: {str(exc).splitlines()[0]}") from exc
    return out


def save_components(components: dict[str, Any], directory: str | Path) -> None:
    """save_pretrained each component into `directory/<name>` (safetensors for weights)."""
    for name, comp in components.items():
        kwargs = {"safe_serialization": True} if isinstance(comp, torch.nn.Module) else {}
        comp.save_pretrained(Path(directory) / name, **kwargs)


def tiny_t5_tokenizer() -> Any:
    """A small T5 tokenizer (Unigram over single characters) built in code, with no download."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, processors
    from transformers import T5TokenizerFast

    chars = string.ascii_letters + string.digits + string.punctuation
    vocab = [("<pad>", 0.0), ("</s>", 0.0), ("<unk>", 0.0), ("\u2581", -2.0)]
    vocab += [("\u2581" + c, -1.0) for c in chars] + [(c, -1.5) for c in chars]
    tok = Tokenizer(models.Unigram(vocab, unk_id=2, byte_fallback=False))
    tok.pre_tokenizer = pre_tokenizers.Metaspace(replacement="\u2581", prepend_scheme="always")
    tok.decoder = decoders.Metaspace(replacement="\u2581", prepend_scheme="always")
    tok.post_processor = processors.TemplateProcessing(
        single="$A </s>", pair="$A </s> $B </s>", special_tokens=[("</s>", 1)]
    )
    return T5TokenizerFast(tokenizer_object=tok, eos_token="</s>", unk_token="<unk>", pad_token="<pad>", extra_ids=0)


def _byte_chars() -> list[str]:
    """GPT-2's printable stand-in for each of the 256 byte values (the CLIP BPE alphabet)."""
    bs = [*range(ord("!"), ord("~") + 1), *range(ord("\u00a1"), ord("\u00ac") + 1), *range(ord("\u00ae"), 256)]
    extra = [b for b in range(256) if b not in bs]
    return [chr(c) for c in bs] + [chr(256 + i) for i in range(len(extra))]


def tiny_clip_tokenizer() -> Any:
    """A small CLIP tokenizer (byte-level BPE with no merges: one token per byte) built in code."""
    from transformers import CLIPTokenizer

    chars = _byte_chars()
    vocab = {tok: i for i, tok in enumerate([*chars, *(c + "</w>" for c in chars)])}
    vocab["<|startoftext|>"], vocab["<|endoftext|>"] = len(vocab), len(vocab) + 1
    return CLIPTokenizer(vocab=vocab, merges=[])


def build_tiny(classes: dict[str, str], spec: dict[str, dict], seed: int = 0) -> dict[str, Any]:
    """Random-initialised components of the given classes with the constructor kwargs in `spec`.

    diffusers models take their kwargs directly, transformers models a config built from them,
    processors their kwargs; a tokenizer entry builds `tiny_t5_tokenizer()` or `tiny_clip_tokenizer()`.
    """
    from transformers import PretrainedConfig, PreTrainedModel

    torch.manual_seed(seed)
    out: dict[str, Any] = {}
    for name, cls_spec in classes.items():
        cls = resolve_class(cls_spec)
        kwargs = dict(spec.get(name) or {})
        if name == "tokenizer":
            out[name] = tiny_clip_tokenizer() if "CLIP" in cls_spec else tiny_t5_tokenizer()
        elif isinstance(cls, type) and issubclass(cls, PreTrainedModel):
            config_cls: type[PretrainedConfig] = cls.config_class
            out[name] = cls(config_cls(**kwargs))
        else:
            out[name] = cls(**kwargs)
    return out
