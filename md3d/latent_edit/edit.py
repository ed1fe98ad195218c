"""The edited latent video: first-frame latent with object and gripper vectors painted along the trajectory."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from md3d.errors import InputError
from md3d.latent_edit.condition import TrajectoryCondition
from md3d.latent_edit.pooling import pool_object_vector, pool_region_vector, resize_mask
from md3d.latent_edit.projection import circle_masks, project_spheres
from md3d.latent_edit.settings import GripperLatentConfig, ObjectLatentConfig

OBJECT_LABEL = 1
GRIPPER_LABEL = 2


@dataclass(frozen=True)
class LatentVectors:
    """The (C,) vectors painted into the latent: the object's, the gripper's and its open / closed biases;
    with `object_latent.source: erase` also the object's start cells (h, w) and the fill painted there."""

    object_vector: torch.Tensor
    gripper_vector: torch.Tensor
    open_bias: torch.Tensor
    closed_bias: torch.Tensor
    source_cells: torch.Tensor | None = None
    source_fill: torch.Tensor | None = None


def _load_vector(path: str, channels: int, like: torch.Tensor) -> torch.Tensor:
    p = Path(path)
    if not p.is_file():
        raise InputError(f"latent vector file {p} not found")
    v = np.load(p, allow_pickle=False).astype(np.float32).reshape(-1)
    if v.shape != (channels,):
        raise InputError(f"latent vector file {p}: expected {channels} values, got {v.shape[0]}")
    return torch.as_tensor(v, dtype=like.dtype, device=like.device)


def trajectory_masks(height: int, width: int, cond: TrajectoryCondition, spatial_factor: int,
                     device: torch.device | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Object and gripper circle masks (T, height, width) bool at latent resolution, one per frame."""
    g = torch.as_tensor(cond.gripper_xyz, device=device)
    o = torch.as_tensor(cond.object_xyz, device=device)
    o_uv, o_r = project_spheres(o, cond.object_radius, cond.K, spatial_factor)
    g_uv, g_r = project_spheres(g, cond.gripper_radius, cond.K, spatial_factor)
    return circle_masks(o_uv, o_r, height, width), circle_masks(g_uv, g_r, height, width)


def gripper_vectors(first_latent: torch.Tensor, cond: TrajectoryCondition, spatial_factor: int,
                    config: GripperLatentConfig, bias_unit: float = 1.0) -> tuple[torch.Tensor, torch.Tensor,
                                                                                 torch.Tensor]:
    """Gripper vector, open bias and closed bias, each (C,), for a first-frame latent (C, h, w).

    The vector is pooled from the gripper's circle in the first frame (the whole-frame mean when the
    gripper projects outside the image) unless the config names a stored vector file. `bias_unit` is one
    scaled-latent unit in the units of `first_latent` (used with `bias_units: scaled`).
    """
    c, h, w = first_latent.shape
    if config.vector_file:
        vec = _load_vector(config.vector_file, c, first_latent)
    else:
        g0 = torch.as_tensor(cond.gripper_xyz[:1], device=first_latent.device)
        uv, r = project_spheres(g0, cond.gripper_radius, cond.K, spatial_factor)
        region = circle_masks(uv, r, h, w)[0]
        vec = pool_region_vector(first_latent, region) if region.any() else first_latent.mean(dim=(-2, -1))
    scale = config.bias_scale * (float(bias_unit) if config.bias_units == "scaled" else 1.0)
    ones = torch.ones(c, dtype=first_latent.dtype, device=first_latent.device)
    open_b = _load_vector(config.open_bias_file, c, first_latent) if config.open_bias_file else scale * ones
    closed_b = _load_vector(config.closed_bias_file, c, first_latent) if config.closed_bias_file else -scale * ones
    return vec, open_b, closed_b


def source_fill(first_latent: torch.Tensor, object_mask: object) -> tuple[torch.Tensor, torch.Tensor]:
    """The object's start cells (h, w) bool (at least half covered, else any covered cell) and the mean
    latent (C,) of the ring of cells around them (the whole frame's mean when there is no ring)."""
    import torch.nn.functional as F

    w = resize_mask(object_mask, *first_latent.shape[-2:]).to(first_latent.device)
    cells = w >= 0.5 if bool((w >= 0.5).any()) else w > 0
    grown = F.max_pool2d(cells[None, None].float(), 3, stride=1, padding=1)[0, 0] > 0
    ring = grown & ~cells
    fill = pool_region_vector(first_latent, ring.float()) if ring.any() else first_latent.mean(dim=(-2, -1))
    return cells, fill


def latent_vectors(first_latent: torch.Tensor, cond: TrajectoryCondition, spatial_factor: int,
                   config: GripperLatentConfig, bias_unit: float = 1.0,
                   object_config: ObjectLatentConfig | None = None) -> LatentVectors:
    """The object vector pooled over the first-frame object mask, and the gripper vector and biases
    (and, with `object_config.source == "erase"`, the start cells and their fill)."""
    obj = pool_object_vector(first_latent, cond.object_mask)
    src = (source_fill(first_latent, cond.object_mask)
           if object_config is not None and object_config.source == "erase" else (None, None))
    return LatentVectors(obj, *gripper_vectors(first_latent, cond, spatial_factor, config, bias_unit), *src)


def _paint_plan(first_latent: torch.Tensor, cond: TrajectoryCondition, spatial_factor: int,
                vectors: LatentVectors) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """What to paint, in order: (cells (T, h, w) with frame 0 empty, values (T, C)) for the erased start
    (if any), the object and the gripper; each later layer's cells are removed from the earlier ones."""
    if first_latent.ndim != 3:
        raise InputError(f"first-frame latent: expected (C, h, w), got {tuple(first_latent.shape)}")
    c, h, w = first_latent.shape
    dev, dt = first_latent.device, first_latent.dtype
    obj_m, grip_m = trajectory_masks(h, w, cond, spatial_factor, device=dev)
    cl = torch.as_tensor(cond.closed, device=dev)
    for name in ("object_vector", "gripper_vector", "open_bias", "closed_bias"):
        v = getattr(vectors, name)
        if tuple(v.shape) != (c,):
            raise InputError(f"{name}: expected ({c},), got {tuple(v.shape)}")
    grip_v = (vectors.gripper_vector.to(device=dev, dtype=dt)
              + torch.where(cl[:, None], vectors.closed_bias.to(device=dev, dtype=dt),
                            vectors.open_bias.to(device=dev, dtype=dt)))
    grip_m[0] = False
    obj_m &= ~grip_m  # the gripper is painted last, over the object
    obj_m[0] = False
    t = obj_m.shape[0]
    layers = []
    if vectors.source_cells is not None:
        src_m = vectors.source_cells.to(dev).expand(t, h, w) & ~obj_m & ~grip_m
        src_m[0] = False
        layers.append((src_m, vectors.source_fill.to(device=dev, dtype=dt).expand(t, c)))
    layers.append((obj_m, vectors.object_vector.to(device=dev, dtype=dt).expand(t, c)))
    layers.append((grip_m, grip_v))
    return layers


def build_edited_latent(first_latent: torch.Tensor, cond: TrajectoryCondition, spatial_factor: int,
                        vectors: LatentVectors) -> torch.Tensor:
    """Edited latent video (T, C, h, w): frame 0 is `first_latent`; later frames paint object then gripper.

    `cond.K` is at image resolution; circles are rasterised at the latent's (h, w) after dividing by
    `spatial_factor`. The gripper colour is `gripper_vector + (closed_bias if closed[t] else open_bias)`.
    """
    layers = _paint_plan(first_latent, cond, spatial_factor, vectors)
    out = first_latent.unsqueeze(0).repeat(cond.num_frames, 1, 1, 1)
    cells = out.permute(0, 2, 3, 1)  # a (T, h, w, C) view: paint whole channel vectors per masked cell
    for mask, values in layers:
        ti, yi, xi = mask.nonzero(as_tuple=True)
        cells[ti, yi, xi] = values[ti]
    return out


def build_pooled_edited_latent(first_latent: torch.Tensor, cond: TrajectoryCondition, spatial_factor: int,
                               vectors: LatentVectors, temporal_factor: int = 4) -> torch.Tensor:
    """`cogvideox_temporal_pool(build_edited_latent(...))` (1 + k, C, h, w) without building the T frames.

    Every later frame differs from the first-frame latent only in painted cells, so each pooled frame is
    the first latent plus the mean over its `temporal_factor` frames of (painted - first) in those cells.
    """
    layers = _paint_plan(first_latent, cond, spatial_factor, vectors)
    t = cond.num_frames
    if (t - 1) % temporal_factor:
        raise InputError(f"CogVideoX needs 1 + {temporal_factor}k frames, got {t}")
    c, h, w = first_latent.shape
    out = first_latent.unsqueeze(0).repeat(1 + (t - 1) // temporal_factor, 1, 1, 1)  # the only big buffer
    flat, base = out.view(-1, c, h * w), first_latent.view(c, h * w)
    channels = torch.arange(c, device=out.device)[None, :]
    for mask, values in layers:  # the layers' cells are disjoint, so their deltas add up
        ti, yi, xi = mask.nonzero(as_tuple=True)
        cell = yi * w + xi
        painted = values[ti]
        delta = (painted - base[:, cell].T) / temporal_factor
        flat.index_put_((((ti - 1) // temporal_factor + 1)[:, None], channels, cell[:, None]), delta, accumulate=True)
    return out


def condition_masks(height: int, width: int, cond: TrajectoryCondition, spatial_factor: int) -> np.ndarray:
    """The painted regions as uint8 labels (T, height, width): 0 none, 1 object, 2 gripper (frame 0 all 0)."""
    obj_m, grip_m = trajectory_masks(height, width, cond, spatial_factor)
    lab = torch.zeros(obj_m.shape, dtype=torch.uint8)
    lab[obj_m] = OBJECT_LABEL
    lab[grip_m] = GRIPPER_LABEL
    lab[0] = 0
    return lab.numpy()
