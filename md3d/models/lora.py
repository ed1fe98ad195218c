"""peft's LoRA layers marked for FSDP: `training.block_wrap_policy` makes each marked layer its own unit."""

from __future__ import annotations

from typing import Any


def mark_lora_layers(module: Any) -> None:
    """Tag peft's LoRA A / B linear layers so `block_wrap_policy` makes them their own FSDP units."""
    from peft.tuners.lora import LoraLayer

    for layer in module.modules():
        if isinstance(layer, LoraLayer):
            for sub in (*layer.lora_A.values(), *layer.lora_B.values()):
                sub._md3d_lora = True
