"""Gradient clipping that Lightning's FSDP precision plugin does not do itself."""

from __future__ import annotations

from typing import Any


def fsdp_clip_grad_norm(strategy: Any, max_norm: float | None, algorithm: str | None) -> bool:
    """Clip the gradients' total norm through the root FSDP module (`clip_grad_norm_` reduces the norm over
    every rank's shards) when `strategy` is FSDP and clipping by norm is asked; True when it clipped."""
    from lightning.pytorch.strategies import FSDPStrategy

    if not isinstance(strategy, FSDPStrategy) or not max_norm or (algorithm or "norm") != "norm":
        return False
    strategy.model.clip_grad_norm_(float(max_norm))
    return True
