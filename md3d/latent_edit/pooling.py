"""Pooled latent vectors: the mean of a latent map over a mask resized to latent resolution."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from md3d.errors import InputError


def resize_mask(mask: object, height: int, width: int) -> torch.Tensor:
    """Resize a (H, W) mask to (height, width) by area averaging; returns the covered fraction per cell."""
    m = mask if isinstance(mask, torch.Tensor) else torch.as_tensor(np.asarray(mask))
    if m.ndim != 2:
        raise InputError(f"mask: expected (H, W), got {tuple(m.shape)}")
    m = m.to(torch.float32)
    if tuple(m.shape) == (height, width):
        return m
    return F.interpolate(m[None, None], size=(height, width), mode="area")[0, 0]


def resize_mask_covered(mask: object, height: int, width: int) -> np.ndarray:
    """A (H, W) mask at (height, width) as float32 0/1: a cell is on when any source pixel under it is
    (max pooling over each cell's footprint), so thin and small objects survive every downscale."""
    m = mask if isinstance(mask, torch.Tensor) else torch.as_tensor(np.asarray(mask))
    if m.ndim != 2:
        raise InputError(f"mask: expected (H, W), got {tuple(m.shape)}")
    m = (m > 0).to(torch.float32)
    if tuple(m.shape) == (height, width):
        return m.numpy()
    return F.adaptive_max_pool2d(m[None, None], (int(height), int(width)))[0, 0].numpy()


def window_mask(mask: object, x0: int, y0: int, width: int, height: int) -> np.ndarray:
    """The (height, width) window of a (H, W) mask whose top-left pixel is (x0, y0), as float32; the parts
    of the window outside the mask (a padded frame) are 0."""
    m = np.asarray(mask, dtype=np.float32)
    out = np.zeros((int(height), int(width)), np.float32)
    ys, xs = slice(max(0, y0), min(m.shape[0], y0 + height)), slice(max(0, x0), min(m.shape[1], x0 + width))
    if ys.stop > ys.start and xs.stop > xs.start:
        out[ys.start - y0:ys.stop - y0, xs.start - x0:xs.stop - x0] = m[ys, xs]
    return out


def pool_region_vector(latent: torch.Tensor, weights: torch.Tensor, name: str = "region") -> torch.Tensor:
    """Mean of `latent` (C, h, w) over the cells of `weights` (h, w) that are at least half covered.

    Regions smaller than half a latent cell everywhere fall back to the coverage-weighted mean, so a tiny
    object still gets its own vector; an empty region raises InputError naming `name`.
    """
    w = weights.to(device=latent.device, dtype=latent.dtype)
    hard = (w >= 0.5).to(latent.dtype)
    if hard.sum() > 0:
        w = hard
    total = w.sum()
    if total <= 0:
        raise InputError(f"{name} mask is empty at latent resolution {tuple(latent.shape[-2:])}")
    return (latent * w).sum(dim=(-2, -1)) / total


def pool_object_vector(latent: torch.Tensor, mask: object) -> torch.Tensor:
    """Object vector (C,): mean of the first-frame latent (C, h, w) over the object mask (H, W) resized."""
    if latent.ndim != 3:
        raise InputError(f"first-frame latent: expected (C, h, w), got {tuple(latent.shape)}")
    return pool_region_vector(latent, resize_mask(mask, *latent.shape[-2:]), name="object")
