"""A LoRA-adapted network as a plain one: the adapters merged into an fp32 copy of the base, on the CPU.

Merging into a half-precision base loses most of a small update: the base weight's bfloat16 spacing is
2^-8 of its magnitude, so an update |dW|/|W| of 1e-3 mostly rounds away. The copy is made tensor by tensor,
straight into fp32 CPU memory (one copy of the network, none on its device), and the merge happens there.
"""

from __future__ import annotations

import copy

import torch


def has_lora(module: torch.nn.Module) -> bool:
    """Whether peft adapter layers are injected anywhere in `module`."""
    from peft.tuners.tuners_utils import BaseTunerLayer

    return any(isinstance(m, BaseTunerLayer) for m in module.modules())


def _cpu_fp32(t: torch.Tensor) -> torch.Tensor:
    t = t.detach()  # copy=True: an fp32 CPU tensor must not be shared with the trained module
    return t.to("cpu", torch.float32 if t.is_floating_point() else t.dtype, copy=True)


def fp32_cpu_copy(module: torch.nn.Module) -> torch.nn.Module:
    """A deep copy of `module` whose parameters and buffers are fp32 (floating ones) on the CPU, each
    tensor copied once from its device (the originals are untouched)."""
    memo: dict[int, object] = {}
    for p in module.parameters():
        memo[id(p)] = torch.nn.Parameter(_cpu_fp32(p), requires_grad=False)
    for b in module.buffers():
        memo[id(b)] = _cpu_fp32(b)
    return copy.deepcopy(module, memo)


def merged_lora_copy(module: torch.nn.Module) -> torch.nn.Module:
    """`module` with its LoRA adapters merged into an fp32 CPU copy of the base and the peft layers removed
    (the diffusers class again); `module` itself when it has no adapters."""
    if not has_lora(module):
        return module
    from diffusers.utils import recurse_remove_peft_layers
    from peft.tuners.tuners_utils import BaseTunerLayer

    out = fp32_cpu_copy(module)
    for m in out.modules():
        if isinstance(m, BaseTunerLayer):
            m.merge()
    recurse_remove_peft_layers(out)
    return out
