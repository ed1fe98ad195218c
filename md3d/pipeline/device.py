"""Device and dtype choice for generation: CUDA with bf16 when present, CPU float32 otherwise."""

from __future__ import annotations

from md3d.errors import InputError

_DTYPES = {"float32": "float32", "fp32": "float32", "bf16": "bfloat16", "bfloat16": "bfloat16",
           "fp16": "float16", "float16": "float16", "half": "float16"}


def resolve_device(name: str | None = "auto") -> str:
    """'auto' -> 'cuda' when torch sees a GPU, else 'cpu'; any other name is checked and returned."""
    import torch

    name = "auto" if name in (None, "") else str(name)
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    try:
        device = torch.device(name)
    except RuntimeError as exc:
        raise InputError(f"device: {name!r} is not a torch device (use auto, cpu, cuda, cuda:N)") from exc
    if device.type == "cuda" and not torch.cuda.is_available():
        raise InputError(f"device={name}: CUDA is not available on this machine (use device=auto or cpu)")
    return name


def resolve_dtype(name: str | None, device: str):
    """'auto' -> bfloat16 on a CUDA device that supports it (else float16), float32 on CPU."""
    import torch

    name = "auto" if name in (None, "") else str(name).lower()
    if name == "auto":
        if device.startswith("cuda"):
            return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
        return torch.float32
    if name not in _DTYPES:
        raise InputError(f"dtype: {name!r} unknown (use auto, float32, bf16 or fp16)")
    return getattr(torch, _DTYPES[name])
