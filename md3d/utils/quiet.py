"""Known third-party noise silenced at its source, so a run prints md3d's own lines and real warnings.

Each entry names the library and the message; anything else those libraries say still shows.
"""

from __future__ import annotations

import logging
import os
import warnings

_installed = False


class _DropMessages(logging.Filter):
    """A logging filter dropping records whose message contains one of `fragments`."""

    def __init__(self, *fragments: str) -> None:
        super().__init__()
        self.fragments = fragments

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        return not any(f in message for f in self.fragments)


def silence_known_noise() -> None:
    """Install the filters (before the libraries are imported, which the logging ones need); the logging
    filters once per process, the warning filter again on every call (a warnings context may have reset it)."""
    global _installed
    # torch.utils._pytree: Lightning's own pytree helpers still test `isinstance(spec, LeafSpec)`.
    warnings.filterwarnings("ignore", message=r"`isinstance\(treespec, LeafSpec\)` is deprecated", category=FutureWarning)
    if _installed:
        return
    _installed = True
    # DeepSpeed (imported by accelerate when installed) logs on every CPU-only process that it found no GPU.
    logging.getLogger("DeepSpeed").addFilter(_DropMessages("Setting accelerator to CPU"))
    # transformers >= 5 without torchvision: `CLIPImageProcessor` (SVD's feature extractor, also imported by
    # diffusers' SVD pipeline module) falls back to `CLIPImageProcessorPil`, the same processing, with a warning.
    logging.getLogger("transformers.utils.import_utils").addFilter(
        _DropMessages("requires torchvision (not installed); falling back to"))
    # huggingface_hub / transformers: tqdm bars for local save_pretrained / from_pretrained of md3d's own
    # folders ("Writing model shards", "Loading weights"); md3d never downloads, so there is nothing to follow.
    os.environ.setdefault("HF_HUB_DISABLE_PROGRESS_BARS", "1")
